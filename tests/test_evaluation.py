"""evaluation: frames, top-K by probability, agent selection, noise through the converter's framing,
DAC, output files, and a real zoo model end to end (in memory; shard-based runs are in test_tables)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import torch

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.evaluation.evaluate import EvalOptions, evaluate
from admbench.evaluation.outputs import write_eval_outputs
from admbench.evaluation.score import score
from admbench.inference.predict import predict
from admbench.models.base import Forecast, ForecastModel, rotation_matrices
from admbench.models.random_scene import random_scenes
from tests.helpers.maps import NoLanes

OFFSETS = torch.tensor([3.0, 0.0, 1.0, 2.0, 4.0, 5.0])  # metres, along the actor's local x axis
PROBS = torch.tensor([0.4, 0.05, 0.2, 0.15, 0.1, 0.1])  # ranked: 3 m, 1 m, 2 m, 4 m, 5 m, 0 m


class Oracle(ForecastModel):
    """Knows the future (batch.y) and forecasts it shifted by known offsets, in HiVT's local frame."""

    name = "oracle"

    def predict(self, batch: Batch, k: int = 6, actor_index=None, sampler=None, steps=None, generator=None):
        idx = batch.agent_index if actor_index is None else actor_index
        rot = rotation_matrices(batch.rotate_angles[idx])  # [A,2,2]
        local = torch.einsum("ati,aij->atj", batch.y[idx], rot)  # HiVT: y_i @ R_i
        traj = local[:, None].repeat(1, k, 1, 1)
        traj[..., 0] += OFFSETS[:k].view(1, k, 1)
        return Forecast(actor_index=idx, trajectories=traj, probabilities=PROBS[:k].expand(len(idx), k).clone())


@pytest.fixture(scope="module")
def scenes():
    return random_scenes(7, 10, num_actors=8, num_lanes=20)


def test_frames_and_top_k_by_probability(scenes) -> None:
    res = evaluate(Oracle(), scenes, EvalOptions(batch_size=4))
    m = res.summary["metrics"]
    assert list(m) == ["K=1", "K=3", "K=6"]
    assert m["K=1"]["minADE"] == pytest.approx(3.0, abs=1e-4) and m["K=1"]["minFDE"] == pytest.approx(3.0, abs=1e-4)
    assert m["K=3"]["minFDE"] == pytest.approx(1.0, abs=1e-4)
    assert m["K=6"]["minADE"] == pytest.approx(0.0, abs=1e-4) and m["K=6"]["MR"] == 0.0
    assert m["K=6"]["brier-minFDE"] == pytest.approx(0.95**2, abs=1e-4)  # the exact mode has p = 0.05
    assert m["K=1"]["p-MR"] == pytest.approx(1.0)  # 3 m > 2 m: a miss
    pred = res.predictions
    assert pred.trajectories.shape == (10, 6, 30, 2) and pred.is_focal.all()
    assert np.all(np.diff(pred.probabilities, axis=1) <= 0)  # stored by descending probability
    truth = np.stack([s.city_positions[s.agent_index, 20:] for s in scenes])
    np.testing.assert_array_equal(pred.ground_truth, truth)
    assert res.per_actor.height == 10 and res.per_actor["best_index_K6"].to_list() == [5] * 10


def test_all_agents(scenes) -> None:
    res = evaluate(Oracle(), scenes, EvalOptions(agents="all", batch_size=3))
    want = sum(int((~s.padding_mask[:, 19:].any(axis=1)).sum()) for s in scenes)
    assert res.predictions.num_actors == want > 10
    assert res.summary["metrics"]["K=6"]["minFDE"] == pytest.approx(0.0, abs=1e-4)
    assert res.summary["metrics_focal"]["K=1"]["minFDE"] == pytest.approx(3.0, abs=1e-4)
    assert int(res.per_actor["is_focal"].sum()) == 10


def test_noise_goes_through_the_converter_and_truth_stays_clean(scenes) -> None:
    clean = evaluate(Oracle(), scenes, EvalOptions())
    tiny = evaluate(Oracle(), scenes, EvalOptions(noise_std=1e-7), city_map=NoLanes())
    # re-framing a (barely) perturbed raw scene with build_scene reproduces the stored frames
    for key in ("minADE", "minFDE"):
        assert tiny.summary["metrics"]["K=6"][key] == pytest.approx(clean.summary["metrics"]["K=6"][key], abs=1e-3)
    noisy = evaluate(Oracle(), scenes, EvalOptions(noise_std=1.0), city_map=NoLanes())
    np.testing.assert_array_equal(noisy.predictions.ground_truth, clean.predictions.ground_truth)
    # the oracle's future is relative to the noisy step 19 and framed by the noisy frames: it lands on the
    # clean future exactly, so the city-frame round trip through noisy frames is consistent
    assert noisy.summary["metrics"]["K=6"]["minFDE"] == pytest.approx(0.0, abs=1e-3)
    from admbench.models.zoo import build_model

    cv = build_model("cv")
    base = evaluate(cv, scenes, EvalOptions()).summary
    hit = evaluate(cv, scenes, EvalOptions(noise_std=1.0), city_map=NoLanes()).summary
    again = evaluate(cv, scenes, EvalOptions(noise_std=1.0), city_map=NoLanes()).summary
    assert hit["metrics"]["K=1"]["minFDE"] > base["metrics"]["K=1"]["minFDE"] + 0.5  # noisy history hurts
    assert again["metrics"] == hit["metrics"]  # the noise is seeded
    with pytest.raises(AdmbenchError, match="--maps"):
        evaluate(Oracle(), scenes, EvalOptions(noise_std=0.5))


def test_dac_and_outputs(scenes, tmp_path: Path) -> None:
    res = evaluate(Oracle(), scenes, EvalOptions(), city_map=NoLanes())
    assert all(v["DAC"] == 1.0 for v in res.summary["metrics"].values())
    res = evaluate(Oracle(), scenes, EvalOptions(), city_map=NoLanes(limit=np.inf))
    assert all(v["DAC"] == 0.0 for v in res.summary["metrics"].values())
    res.summary.update({"split": "val", "command": "admbench eval ...", "device": "cpu"})
    paths = write_eval_outputs(res, tmp_path / "out")
    df = pl.read_parquet(paths["parquet"])
    assert df.height == 10 and {"seq_id", "track_id", "minFDE_K6", "DAC_K1", "brier-minFDE_K6"} <= set(df.columns)
    assert json.loads(paths["json"].read_text())["metrics"]["K=6"]["DAC"] == 0.0
    md = paths["markdown"].read_text()
    assert "| 6 |" in md and "admbench eval" in md


def test_test_split_has_nothing_to_score() -> None:
    test_scenes = random_scenes(1, 3, with_future=False)
    pred = predict(ConstantLocal(), test_scenes, EvalOptions())
    assert pred.ground_truth is None and pred.trajectories.shape == (3, 6, 30, 2)
    with pytest.raises(AdmbenchError, match="no future"):
        score(pred)


class ConstantLocal(ForecastModel):
    name = "constant"

    def predict(self, batch, k=6, actor_index=None, sampler=None, steps=None, generator=None):
        idx = batch.agent_index if actor_index is None else actor_index
        return Forecast(idx, torch.zeros(len(idx), k, 30, 2), None)


def test_bad_options(scenes) -> None:
    with pytest.raises(AdmbenchError, match="agents"):
        evaluate(Oracle(), scenes, EvalOptions(agents="some"))
    with pytest.raises(AdmbenchError, match="noise"):
        evaluate(Oracle(), scenes, EvalOptions(noise_std=-1.0))


def test_zoo_model_end_to_end(scenes) -> None:
    from admbench.models.zoo import build_model

    cfg = dict(hidden=16, num_heads=2, num_temporal_layers=1, num_global_layers=1, denoiser_layers=1,
               denoiser_heads=2, estimator_enc_width=16, estimator_dec_width=16, diffusion_steps=50)
    model = build_model("adm", cfg)
    a = evaluate(model, scenes[:4], EvalOptions(seed=3))
    b = evaluate(model, scenes[:4], EvalOptions(seed=3))
    assert a.summary["metrics"] == b.summary["metrics"]  # seeded sampling
    assert np.isfinite(a.summary["metrics"]["K=6"]["brier-minFDE"])
    d = evaluate(model, scenes[:4], EvalOptions(sampler="ddim", steps=5))
    assert set(d.summary["metrics"]["K=6"]) >= {"minADE", "p-minFDE"}


@pytest.mark.realdata
def test_real_sample_city_frame_equals_local_frame_and_dac(real_root: Path, real_maps: Path, tmp_path: Path) -> None:
    """On the five real sample scenes: city-frame metrics equal scene-frame ones (HiVT's y), DAC runs on
    the real raster, and noise through the real map's framing is seeded and leaves the truth clean."""
    from admbench.convert.convert import ConvertOptions, convert
    from admbench.data.batch import collate
    from admbench.maps.hdmap import HDMap
    from admbench.metrics.argoverse1 import forecasting_metrics
    from admbench.models.base import local_to_scene
    from admbench.models.zoo import build_model
    from admbench.shards.shardset import ShardSet

    convert([real_root / "forecasting_sample"], real_maps, tmp_path / "shards",
            ConvertOptions(formats=("parquet",), progress=False))
    scenes = list(ShardSet.open(tmp_path / "shards").iter_scenes("sample"))
    assert len(scenes) == 5
    cv, hd = build_model("cv"), HDMap(real_maps)
    res = evaluate(cv, scenes, EvalOptions(agents="all"), city_map=hd)
    batch = collate(scenes)
    idx = torch.nonzero(~batch.padding_mask[:, 19:].any(dim=1)).flatten()
    fc = cv.predict(batch, k=6, actor_index=idx)
    scene_pred = local_to_scene(fc, batch).double().numpy()
    truth = (batch.y[idx] + batch.positions[idx, 19][:, None]).double().numpy()
    local = forecasting_metrics(scene_pred, truth, fc.probabilities.double().numpy(), k=6)
    for key in ("minADE", "minFDE", "MR"):
        assert res.summary["metrics"]["K=6"][key] == pytest.approx(local[key], abs=1e-3)
    assert 0.0 <= res.summary["metrics"]["K=6"]["DAC"] <= 1.0
    noisy = evaluate(cv, scenes, EvalOptions(noise_std=0.5), city_map=hd)
    again = evaluate(cv, scenes, EvalOptions(noise_std=0.5), city_map=hd)
    assert noisy.summary["metrics"] == again.summary["metrics"]
    clean = evaluate(cv, scenes, EvalOptions())
    np.testing.assert_array_equal(noisy.predictions.ground_truth, clean.predictions.ground_truth)
    assert noisy.summary["metrics"]["K=1"]["minFDE"] != clean.summary["metrics"]["K=1"]["minFDE"]


def test_a_model_with_another_radius_than_its_shards_is_refused(tmp_path: Path) -> None:
    """The shards keep lanes within the radius they were converted with; a model configured with
    another radius would silently see lanes cut there, so loading it against them is refused."""
    from admbench.inference.load import check_fits_shards, load_model_or_baseline
    from admbench.models.random_scene import random_scene
    from admbench.models.zoo import build_model
    from admbench.shards.write import write_shard_set

    rng = np.random.default_rng(0)
    write_shard_set(tmp_path, {"train": [random_scene(rng, 3, 4, seq_id=1, radius=30.0)]}, radius=30.0)
    with pytest.raises(AdmbenchError, match=r"model 'adm' was configured with radius 50.0 \(shards: 30.0\)"):
        check_fits_shards(build_model("adm", {"hidden": 16}), tmp_path)
    check_fits_shards(build_model("adm", {"hidden": 16, "radius": 30.0}), tmp_path)  # same radius: fine
    model, meta = load_model_or_baseline("cv", "cpu", shards=tmp_path)  # no lanes, no radius: fine
    assert meta["checkpoint"] is None and model.name == "cv"


class Diverged(Oracle):
    """The oracle with one actor's forecast (or probabilities) turned into NaN: a broken checkpoint."""

    name = "diverged"

    def __init__(self, where: str) -> None:
        super().__init__()
        self.where = where

    def predict(self, batch: Batch, k: int = 6, actor_index=None, sampler=None, steps=None, generator=None):
        fc = super().predict(batch, k, actor_index, sampler, steps, generator)
        target = fc.trajectories if self.where == "trajectory" else fc.probabilities
        target.view(-1)[-1] = float("nan")
        return fc


@pytest.mark.parametrize("where", ["trajectory", "probability"])
def test_non_finite_forecasts_are_refused_naming_the_checkpoint(scenes, where: str) -> None:
    with pytest.raises(AdmbenchError) as err:
        evaluate(Diverged(where), scenes, EvalOptions(device="cpu"), source="run/stage2.pt")
    text = str(err.value)
    assert text.startswith(f"run/stage2.pt: model diverged forecast a non-finite {where} for scene ")
    assert "\n" not in text and "its weights or that scene are broken" in text


def test_non_finite_metrics_are_refused(scenes, monkeypatch: pytest.MonkeyPatch) -> None:
    from admbench.evaluation import evaluate as module

    real = module.score

    def nan_score(*args, **kwargs):
        per_actor, metrics = real(*args, **kwargs)
        metrics["K=6"]["minFDE"] = float("nan")
        return per_actor, metrics

    monkeypatch.setattr(module, "score", nan_score)
    with pytest.raises(AdmbenchError, match=r"^ck.pt: model oracle: metric\(s\) minFDE at K=6 are not finite$"):
        evaluate(Oracle(), scenes, EvalOptions(device="cpu"), source="ck.pt")
