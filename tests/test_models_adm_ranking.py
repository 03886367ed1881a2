"""ADM's ranking path and the stage-2 recipe options: the probability of a mode stays with that mode's
trajectory through estimator -> denoiser -> heads -> sorting, the constant-velocity anchor of the
priors, relaxed winner-takes-all and the central mode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from admbench.data.batch import collate
from admbench.errors import AdmbenchError
from admbench.inference.forecast import forecast_batch
from admbench.inference.options import SamplerOptions
from admbench.models.cv import constant_velocity
from admbench.models.losses import laplace_nll, other_modes_nll, summed_l2
from admbench.models.random_scene import random_scenes
from admbench.models.zoo import build_model
from tests.helpers.zoo import SMALL_DIFF

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def batch():
    return collate(random_scenes(5, 3, num_actors=6, num_lanes=30))


def adm(**overrides: object):
    torch.manual_seed(0)
    return build_model("adm", {**SMALL_DIFF, **overrides}).eval()


def test_probabilities_follow_their_modes_through_the_sort(batch, monkeypatch) -> None:
    """Give one mode (a different one per actor) the highest logit: after forecast_batch sorts by
    probability, the first forecast must be that mode's trajectory."""
    model = adm()
    a = int(batch.agent_index.shape[0])
    favourite = torch.arange(a) % 6 + 0  # actor i favours mode i mod 6
    logits = torch.full((a, 6), -3.0)
    logits[torch.arange(a), favourite] = 3.0
    monkeypatch.setattr(model.heads, "logits", lambda feats, trajectories=None: logits.to(feats.dtype))
    g = torch.Generator().manual_seed(1)
    raw = model.predict(batch, k=6, generator=g)
    g = torch.Generator().manual_seed(1)
    fc = forecast_batch(model, batch, None, SamplerOptions(k=6), g, frame="scene")
    assert np.all(np.diff(fc.probabilities, axis=1) <= 0)
    origin = batch.positions[batch.agent_index, batch.num_history - 1].double().numpy()
    rot = batch.rotate_angles[batch.agent_index].double().numpy()
    c, s = np.cos(rot), np.sin(rot)
    mats = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # local -> scene
    for i in range(a):
        want = raw.trajectories[i, favourite[i]].double().numpy() @ mats[i].T + origin[i]
        np.testing.assert_allclose(fc.trajectories[i, 0], want, atol=1e-4)
        assert fc.probabilities[i, 0] == pytest.approx(float(torch.softmax(logits[i], 0)[favourite[i]]), rel=1e-6)


def test_cv_anchor_and_increments_shape_the_priors(batch) -> None:
    plain, anchored = adm(), adm(estimator_anchor="cv", trajectory_scale=2.0)
    anchored.load_state_dict(plain.state_dict())
    idx = batch.agent_index
    with torch.no_grad():
        phi = anchored.encode(batch, idx)[2]
        diff = anchored.prior(batch, idx, phi) - plain.prior(batch, idx, phi)
    cv = constant_velocity(batch, idx, anchored.config.num_future) / 2.0
    assert float(cv.abs().max()) > 0.1  # the scenes' actors move
    torch.testing.assert_close(diff, cv[:, None].expand_as(diff), atol=1e-5, rtol=0)
    summed = adm(estimator_increments=True)
    summed.load_state_dict(plain.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(summed.prior(batch, idx, phi), plain.prior(batch, idx, phi).cumsum(2))
    with pytest.raises(AdmbenchError, match="estimator_anchor must be none or cv"):
        adm(estimator_anchor="kmeans")


def test_other_modes_nll_is_the_nll_of_the_losing_modes() -> None:
    torch.manual_seed(3)
    traj, y = torch.randn(4, 3, 30, 2), torch.randn(4, 30, 2)
    mask = torch.ones(4, 30, dtype=torch.bool)
    mask[1, 20:] = False
    scale = torch.rand(4, 30, 2) + 0.5
    l2 = summed_l2(traj, y, mask)
    best = l2.argmin(1)
    lose = [(i, k) for i in range(4) for k in range(3) if k != int(best[i])]
    want = laplace_nll(torch.stack([traj[i, k] for i, k in lose]), torch.stack([scale[i] for i, _ in lose]),
                       torch.stack([y[i] for i, _ in lose]), torch.stack([mask[i] for i, _ in lose]))
    torch.testing.assert_close(other_modes_nll(traj, l2, scale, y, mask), want)


def test_stage2_options_change_only_their_term(batch) -> None:
    """epsilon 0 and central weight 0 are the paper's loss; each option adds exactly its term."""
    def stage2(**overrides: object) -> dict[str, torch.Tensor]:
        model = adm(**overrides)
        model.configure_stage(2)
        torch.manual_seed(7)  # the sampler's injected noise
        return {k: v.detach() for k, v in model.losses(batch, 2).items()}

    base = stage2()
    assert float(base["loss"]) == pytest.approx(float(base["nll"] + base["cls"]), rel=1e-6)
    relaxed, central = stage2(stage2_wta_epsilon=0.2), stage2(stage2_central_weight=0.5)
    assert float(relaxed["cls"]) == pytest.approx(float(base["cls"]), rel=1e-6)
    assert float(central["cls"]) == pytest.approx(float(base["cls"]), rel=1e-6)
    assert float(relaxed["nll"]) != pytest.approx(float(base["nll"]), rel=1e-4)
    assert float(central["nll"]) > float(base["nll"])
