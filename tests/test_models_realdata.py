"""The zoo on real Argoverse 1 scenes (forecasting_sample, converted here): every model trains a
step and predicts finite forecasts; skipped without the real data pack."""

from __future__ import annotations

import pytest
import torch

from admbench.data.batch import collate
from admbench.models.zoo import MODEL_NAMES
from tests.helpers.zoo import small

pytestmark = [pytest.mark.realdata, pytest.mark.usefixtures("one_torch_thread")]


@pytest.fixture(scope="module")
def real_batch(real_root):
    from admbench.convert.convert import convert_scene
    from admbench.maps.hdmap import HDMap

    hd = HDMap(real_root / "map_files")
    files = sorted((real_root / "forecasting_sample" / "data").glob("*.csv"))
    if not files:
        files = sorted((real_root / "forecasting_sample").rglob("*.csv"))
    scenes = [convert_scene(f.read_bytes(), name=str(f), split="sample", seq_id=int(f.stem), hdmap=hd, radius=50.0)
              for f in files]
    assert scenes
    return collate(scenes)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_real_scenes_train_and_predict(real_batch, name: str) -> None:
    torch.manual_seed(0)
    model = small(name)
    for stage in model.stages:
        model.configure_stage(stage)
        model.train()
        out = model.losses(real_batch, stage)
        assert bool(torch.isfinite(out["loss"]))
        out["loss"].backward()
    f = model.predict(real_batch, sampler="ddim" if name in ("ddpm", "adm") else None,
                      steps=5 if name in ("ddpm", "adm") else None)
    assert f.trajectories.shape == (real_batch.num_scenes, 6, 30, 2)
    assert bool(torch.isfinite(f.trajectories).all()) and torch.allclose(f.probabilities.sum(-1),
                                                                        torch.ones(real_batch.num_scenes))


def test_constant_velocity_is_a_sane_floor(real_batch) -> None:
    """CV's final displacement error on the sample AGENTs is finite and below 30 m."""
    f = small("cv").predict(real_batch, k=1)
    from admbench.models.targets import local_future

    y, mask = local_future(real_batch)
    agents = real_batch.agent_index
    fde = (f.trajectories[:, 0, -1] - y[agents, -1]).norm(dim=-1)
    assert bool(mask[agents].all()) and float(fde.max()) < 30.0
