"""Priors without a learned estimator: mixture moments, exactness on Gaussian data, K-means anchors,
the anchor file, and the forecaster that runs gamma DDPM steps from them."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from admbench.data.batch import collate
from admbench.errors import AdmbenchError
from admbench.models.diffusion import NoiseSchedule
from admbench.models.priors import (
    AnchoredPrior,
    GaussianMarginalPrior,
    PriorForecaster,
    kmeans,
    load_anchors,
    mixture_moments,
    save_anchors,
)
from admbench.models.random_scene import random_scenes
from admbench.models.samplers import ADMSampler, run_sampler
from admbench.models.zoo import build_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = {"hidden": 16, "num_heads": 2, "num_temporal_layers": 1, "num_global_layers": 1}


class _FixedPredictor(nn.Module):
    """A 'HiVT' whose forecast is a fixed Laplace mixture, whatever the scene."""

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor, logits: torch.Tensor) -> None:
        super().__init__()
        self.loc, self.scale, self.logits = loc, scale, logits

    def forward(self, batch, idx):  # noqa: ANN001, ANN201 - HiVTModel.forward's contract
        a = idx.shape[0]
        return (self.loc.expand(a, *self.loc.shape), self.scale.expand(a, *self.scale.shape),
                self.logits.expand(a, *self.logits.shape))


def test_mixture_moments_equal_the_mixture_covariance() -> None:
    g = torch.Generator().manual_seed(0)
    loc = torch.randn(3, 4, 30, 2, generator=g, dtype=torch.float64)
    scale = torch.rand(3, 4, 30, 2, generator=g, dtype=torch.float64) + 0.1
    pi = torch.softmax(torch.randn(3, 4, generator=g, dtype=torch.float64), -1)
    mean, factors, diag = mixture_moments(loc, scale, pi)
    for a in range(3):
        lk = loc[a].reshape(4, 60)
        m = (pi[a, :, None] * lk).sum(0)
        cov = sum(pi[a, k] * (torch.outer(lk[k] - m, lk[k] - m) + torch.diag(2 * scale[a, k].reshape(60) ** 2))
                  for k in range(4))
        assert torch.allclose(mean[a], m) and torch.allclose(factors[a].T @ factors[a] + torch.diag(diag[a]), cov)


def test_gaussian_prior_samples_the_forward_marginal() -> None:
    """Empirical mean and covariance of x_t samples = sqrt(ab) m and ab C + (1 - ab) I."""
    g = torch.Generator().manual_seed(1)
    loc = torch.randn(3, 30, 2, generator=g) * 2
    scale = torch.rand(3, 30, 2, generator=g) * 0.3 + 0.05
    logits = torch.tensor([0.0, 1.0, -1.0])
    prior = GaussianMarginalPrior(_FixedPredictor(loc, scale, logits))
    ab, unit = 0.7, 2.0
    xt = prior.sample(None, torch.zeros(4000), 20, ab, unit, torch.Generator().manual_seed(2))
    flat = xt.reshape(-1, 60).double()
    mean, factors, diag = mixture_moments(loc[None].double() / unit, scale[None].double() / unit,
                                          torch.softmax(logits, -1)[None].double())
    cov = ab * (factors[0].T @ factors[0] + torch.diag(diag[0])) + (1 - ab) * torch.eye(60, dtype=torch.float64)
    assert (flat.mean(0) - math.sqrt(ab) * mean[0]).abs().max() < 0.02
    assert (torch.cov(flat.T) - cov).abs().max() < 0.03


@pytest.mark.parametrize("gamma", [1, 5, 200, 1000])
def test_gaussian_prior_then_gamma_ddpm_steps_is_exact_on_gaussian_data(gamma: int) -> None:
    """Data N(mu, sd^2) per coordinate = a one-mode Laplace 'forecast' with 2 b^2 = sd^2; the prior at
    x_{gamma-1} followed by gamma DDPM steps with the closed-form denoiser returns N(mu, sd^2)."""
    s = NoiseSchedule(1000)
    mu, sd, unit = 1.5, 0.3, 1.0
    pred = _FixedPredictor(torch.full((1, 30, 2), mu), torch.full((1, 30, 2), sd / math.sqrt(2)), torch.zeros(1))
    start = GaussianMarginalPrior(pred).sample(None, torch.zeros(300), 6, float(s.alpha_bar[gamma - 1]), unit,
                                                torch.Generator().manual_seed(3)).double()

    def eps_opt(x: torch.Tensor, t: int) -> torch.Tensor:
        ab = float(s.alpha_bar[t])
        return math.sqrt(1 - ab) * (x - math.sqrt(ab) * mu) / (ab * sd**2 + 1 - ab)

    out = run_sampler(ADMSampler(s, gamma=gamma), eps_opt, start.reshape(-1, 30, 2), torch.Generator().manual_seed(4))
    assert abs(out.mean().item() - mu) < 0.01 and abs(out.std().item() - sd) < 0.01


def test_anchored_prior_is_the_forward_process_of_the_anchors() -> None:
    anchors = torch.randn(6, 30, 2) * 10
    prior = AnchoredPrior(anchors)
    ab, unit = 0.99, 10.0
    xt = prior.sample(None, torch.zeros(2000), 6, ab, unit, torch.Generator().manual_seed(0))
    assert xt.shape == (2000, 6, 30, 2)
    assert torch.allclose(xt.mean(0), math.sqrt(ab) * anchors / unit, atol=0.01)
    assert abs(xt.std(0).mean().item() - math.sqrt(1 - ab)) < 0.005
    assert prior.sample(None, torch.zeros(1), 12, ab, unit, None).shape == (1, 12, 30, 2)  # anchors cycled
    with pytest.raises(AdmbenchError, match="anchors must be"):
        AnchoredPrior(torch.zeros(6, 29, 2))


def test_kmeans_finds_separated_clusters_and_is_seeded() -> None:
    g = torch.Generator().manual_seed(0)
    centres = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    pts = torch.cat([c + 0.1 * torch.randn(50, 2, generator=g) for c in centres])
    found = kmeans(pts, 4, seed=1)
    order = torch.cdist(centres, found).argmin(1)
    assert sorted(order.tolist()) == [0, 1, 2, 3]
    assert torch.allclose(found[order], centres, atol=0.05)
    assert torch.equal(kmeans(pts, 4, seed=1), found)
    with pytest.raises(AdmbenchError, match="at least"):
        kmeans(pts[:3], 4)


def test_anchor_file_round_trip_and_refusals(tmp_path) -> None:  # noqa: ANN001 - pytest fixture
    anchors = torch.randn(6, 30, 2)
    path = save_anchors(tmp_path / "anchors.pt", {"format": "admbench-anchors", "anchors": anchors, "k": 6})
    assert torch.equal(load_anchors(path), anchors)
    torch.save({"format": "admbench-anchors", "anchors": torch.zeros(6, 3)}, tmp_path / "bad.pt")
    with pytest.raises(AdmbenchError, match="anchors must be finite"):
        load_anchors(tmp_path / "bad.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(AdmbenchError, match="not a readable anchor file"):
        load_anchors(tmp_path / "junk.pt")
    with pytest.raises(AdmbenchError, match="not found"):
        load_anchors(tmp_path / "missing.pt")


class _Evil:
    def __reduce__(self):  # noqa: ANN204 - a pickle that would run code
        return (print, ("pwned",))


def test_anchor_file_never_unpickles_objects(tmp_path) -> None:  # noqa: ANN001 - pytest fixture
    torch.save({"format": "admbench-anchors", "anchors": torch.zeros(6, 30, 2), "x": _Evil()}, tmp_path / "evil.pt")
    with pytest.raises(AdmbenchError, match="not a readable anchor file"):
        load_anchors(tmp_path / "evil.pt")


def test_prior_forecaster_runs_gamma_steps_on_a_real_model() -> None:
    torch.manual_seed(0)
    diff = build_model("ddpm", {**SMALL, "denoiser_layers": 1, "denoiser_heads": 2, "diffusion_steps": 100})
    hivt = build_model("hivt", SMALL)
    batch = collate(random_scenes(5, 3, num_actors=6, num_lanes=30))
    calls = []
    orig = diff.denoiser.condition

    def spy(steps, phi):  # noqa: ANN001, ANN202 - the denoiser conditions once per step it will run
        calls.extend(torch.unique_consecutive(steps).tolist())
        return orig(steps, phi)

    diff.denoiser.condition = spy
    for prior in (GaussianMarginalPrior(hivt), AnchoredPrior(torch.randn(6, 30, 2) * 5)):
        model = PriorForecaster(diff, prior)
        calls.clear()
        fc = model.predict(batch, k=6, generator=torch.Generator().manual_seed(0))
        assert calls == [4, 3, 2, 1, 0]
        assert fc.trajectories.shape == (3, 6, 30, 2) and torch.isfinite(fc.trajectories).all()
        assert torch.allclose(fc.probabilities, torch.full((3, 6), 1 / 6))
        again = model.predict(batch, k=6, generator=torch.Generator().manual_seed(0))
        assert torch.equal(fc.trajectories, again.trajectories)
        calls.clear()
        model.predict(batch, k=6, steps=2)
        assert calls == [1, 0]
    with pytest.raises(AdmbenchError, match="gamma must be"):
        model.predict(batch, k=6, steps=0)
