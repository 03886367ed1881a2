"""The inference-only fast paths give the numbers of the retained training path (float round-off).

Under ``torch.inference_mode`` in eval mode the attention drops key biases, adds value biases per
node, and the denoiser runs its own transformer layers (``admbench.models.layers.inference_path``);
under ``torch.no_grad`` the same modules take the original path. Fresh models have zero biases and
LayerNorm at (1, 0), which would hide a bias handled wrongly, so every parameter is drawn at random
first. ``tests/test_models_speed.py`` separately pins both paths to numbers saved before the speed work.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from admbench.data.batch import collate
from admbench.models.random_scene import random_scene, random_scenes
from admbench.models.zoo import build_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _randomised(name: str, config: dict) -> torch.nn.Module:
    torch.manual_seed(7)
    model = build_model(name, config).eval()
    gen = torch.Generator().manual_seed(8)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn(p.shape, generator=gen) * (0.3 if p.dim() > 1 else 0.5))
    return model


@pytest.fixture(scope="module")
def adm() -> torch.nn.Module:
    return _randomised("adm", {"hidden": 32, "num_modes": 6, "num_heads": 4, "denoiser_heads": 4})


@pytest.fixture(scope="module")
def batch():  # noqa: ANN201 - Batch
    return collate(random_scenes(3, 11, num_actors=12, num_lanes=50))


def test_encoder_fast_path_equals_training_path(adm, batch) -> None:  # noqa: ANN001
    for targets in (None, batch.agent_index):
        with torch.no_grad():
            slow = adm.encoder(batch, targets)
        with torch.inference_mode():
            fast = adm.encoder(batch, targets)
        scale = float(slow.global_.abs().max())
        assert scale > 0.1
        np.testing.assert_allclose(fast.local.numpy(), slow.local.numpy(), rtol=1e-4, atol=1e-5 * scale)
        np.testing.assert_allclose(fast.global_.numpy(), slow.global_.numpy(), rtol=1e-4, atol=1e-5 * scale)


def test_denoiser_fast_path_equals_training_path(adm) -> None:  # noqa: ANN001
    gen = torch.Generator().manual_seed(9)
    x = torch.randn((18, adm.config.num_future, 2), generator=gen)
    t = torch.randint(0, 1000, (18,), generator=gen)
    phi = torch.randn((18, 32), generator=gen)
    with torch.no_grad():
        slow = adm.denoiser(x, t, phi)
    with torch.inference_mode():
        fast = adm.denoiser(x, t, phi)
    np.testing.assert_allclose(fast.numpy(), slow.numpy(), rtol=1e-4, atol=1e-5 * float(slow.abs().max()))


@pytest.mark.parametrize("sampler", ["adm", "ddim"])
def test_forecast_fast_path_equals_training_path(adm, batch, sampler: str) -> None:  # noqa: ANN001
    """predict (inference mode) against the same steps run by hand under no_grad on the old path."""
    steps = 4 if sampler == "ddim" else None
    fc = adm.predict(batch, k=6, sampler=sampler, steps=steps, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        local, glob, phi = adm.encode(batch, batch.agent_index)
        smp = adm.sampler(sampler, steps)
        gen = torch.Generator().manual_seed(3)
        start = adm.estimator(phi).prior if sampler == "adm" else None
        traj = adm.run(smp, phi, 6, start=start, generator=gen)
        probs = torch.softmax(adm.heads.logits(adm.heads.features(local, glob)), -1)
    np.testing.assert_allclose(fc.trajectories.numpy(), traj.numpy(), rtol=1e-4,
                               atol=1e-4 * float(traj.abs().max()))
    if sampler == "adm":
        np.testing.assert_allclose(fc.probabilities.numpy(), probs.numpy(), rtol=1e-4, atol=1e-6)


def test_paper_size_fast_path_equals_training_path() -> None:
    """Hidden 128, 8 heads (1/sqrt(16) is exact, so only the biases and the layer rewrite differ)."""
    model = _randomised("hivt", {"hidden": 128, "num_modes": 6})
    scene = collate([random_scene(np.random.default_rng(0), num_actors=20, num_lanes=120, extent=60.0)])
    with torch.no_grad():
        slow = model(scene, scene.agent_index)
    with torch.inference_mode():
        fast = model(scene, scene.agent_index)
    for a, b in zip(fast, slow):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-4, atol=1e-5 * float(b.abs().max()))


def test_fast_path_is_taken_and_comparison_can_fail(adm, batch) -> None:  # noqa: ANN001
    """The fast path runs under inference mode only, and a wrong value bias would be caught."""
    from admbench.models.layers import GatedGraphAttention

    calls = []
    original = GatedGraphAttention.attend_unbiased

    def spy(self, center, key, value, value_bias, dst):  # noqa: ANN001, ANN202
        calls.append(1)
        return original(self, center, key, value, value_bias * 1.01, dst)

    GatedGraphAttention.attend_unbiased = spy
    try:
        with torch.no_grad():
            slow = adm.encoder(batch).local
        assert not calls
        with torch.inference_mode():
            fast = adm.encoder(batch).local
        assert calls
    finally:
        GatedGraphAttention.attend_unbiased = original
    assert not np.allclose(fast.numpy(), slow.numpy(), rtol=1e-4, atol=1e-5)
