"""The speed work changed no output: today's models against numbers saved from the code before it.

The references (``tests/data/speed_reference.npz``) were written by ``tests/helpers/speed_reference.py`` on
commit 85e0379 (before the fused attention, node-side key/value projections and trimmed global
layer); same seeds, same scenes, same weights. Tolerances are float32 round-off of a reordered sum.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.helpers.speed_reference import PATH, compute

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def now_and_then() -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    with np.load(PATH) as ref:
        return compute(), dict(ref)


@pytest.mark.parametrize("key", ["small_local", "small_global", "small_t_local", "small_t_global", "small_t_phi"])
def test_encoder_outputs_unchanged(now_and_then, key: str) -> None:  # noqa: ANN001
    now, then = now_and_then
    np.testing.assert_allclose(now[key], then[key], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("key", ["small_adm_traj", "small_adm_prob", "small_ddim_traj", "small_ddim_prob",
                                 "paper_adm_traj", "paper_adm_prob"])
def test_forecasts_unchanged(now_and_then, key: str) -> None:  # noqa: ANN001
    now, then = now_and_then
    np.testing.assert_allclose(now[key], then[key], rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("stage", [1, 2])
def test_training_step_unchanged(now_and_then, stage: int) -> None:  # noqa: ANN001
    """Same seed, train mode (dropout on): same losses and same gradients, parameter by parameter."""
    now, then = now_and_then
    keys = [k for k in then if k.startswith(f"train{stage}_")]
    assert f"train{stage}_loss" in keys
    for key in keys:
        np.testing.assert_allclose(now[key], then[key], rtol=2e-4, atol=1e-5, err_msg=key)


def test_reference_is_sensitive() -> None:
    """The comparison can fail: scaling one layer's weights by 1 % moves the outputs beyond it."""
    from tests.helpers.speed_reference import inputs

    small, batch, _, _ = inputs()
    with torch.no_grad():
        small.encoder.aa_layers[0].lin_v.weight.mul_(1.01)
        local = small.eval().encoder(batch).local.numpy()
    with np.load(PATH) as ref:
        assert not np.allclose(local, ref["small_local"], rtol=1e-4, atol=1e-5)


def test_conditioning_blocks_change_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    """DDIM-7 with the conditioning in blocks of one step equals it in one batch of all steps."""
    import admbench.models.adm as adm
    from tests.helpers.speed_reference import inputs

    small, batch, _, _ = inputs()

    def run() -> np.ndarray:
        f = small.predict(batch, k=6, sampler="ddim", steps=7, generator=torch.Generator().manual_seed(2))
        return f.trajectories.numpy()

    whole = run()
    monkeypatch.setattr(adm, "CONDITION_ROWS", 1)
    # Blocks of one step run other GEMM shapes, so BLAS may round differently: the trajectories of
    # these untrained weights reach ~2x10^3 m, and on an AMD EPYC VM a coordinate near 0.3 m that is
    # the difference of such terms moved by 5e-5 m (below one float32 ulp of the terms). The
    # absolute tolerance is therefore ten ulps of the trajectories' scale; a wrong block would move
    # them by metres.
    scale = float(np.abs(whole).max())
    np.testing.assert_allclose(run(), whole, rtol=1e-5, atol=1e-6 * scale)
