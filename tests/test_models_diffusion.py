"""Schedule identities, DDPM posterior, DDIM exactness with the true noise, ADM step count."""

from __future__ import annotations

import math

import pytest
import torch

from admbench.models.diffusion import NoiseSchedule
from admbench.models.samplers import (
    ADMSampler,
    DDIMSampler,
    DDPMSampler,
    ddim_timesteps,
    make_sampler,
    run_sampler,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_schedule_tables() -> None:
    s = NoiseSchedule()
    assert s.betas[0].item() == pytest.approx(1e-4) and s.betas[-1].item() == pytest.approx(0.02)
    assert torch.allclose(s.alpha_bar, torch.cumprod(1 - s.betas, 0))
    assert s.alpha_bar_prev[0] == 1 and torch.equal(s.alpha_bar_prev[1:], s.alpha_bar[:-1])
    c = NoiseSchedule(kind="cosine")
    assert bool((c.alpha_bar[1:] < c.alpha_bar[:-1]).all()) and 0 < c.alpha_bar[-1] < 1e-3
    with pytest.raises(ValueError):
        NoiseSchedule(kind="nope")


@pytest.mark.parametrize("kind", ["linear", "cosine"])
def test_q_sample_and_conversions(kind: str) -> None:
    s = NoiseSchedule(kind=kind)
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(7, 30, 2, generator=g, dtype=torch.float64)
    eps = torch.randn(7, 30, 2, generator=g, dtype=torch.float64)
    t = torch.tensor([0, 1, 10, 100, 500, 998, 999])
    x_t = s.q_sample(x0, t, eps)
    ab = s.alpha_bar[t][:, None, None]
    assert torch.allclose(x_t, ab.sqrt() * x0 + (1 - ab).sqrt() * eps)
    assert torch.allclose(s.eps_to_x0(x_t, t, eps), x0, atol=1e-9)
    assert torch.allclose(s.x0_to_eps(x_t, t, x0), eps, atol=1e-9)
    e2, x2 = s.split_output(x0, x_t, t, "sample")
    assert torch.allclose(e2, eps, atol=1e-9) and torch.equal(x2, x0)


def test_posterior_matches_bayes_closed_form() -> None:
    """q(x_{t-1} | x_t, x0) from the product of N(sqrt(ab_{t-1}) x0, 1 - ab_{t-1}) and
    N(x_t; sqrt(a_t) x_{t-1}, beta_t), against the schedule's coefficients."""
    s = NoiseSchedule()
    g = torch.Generator().manual_seed(1)
    x0 = torch.randn(5, 30, 2, generator=g, dtype=torch.float64)
    x_t = torch.randn(5, 30, 2, generator=g, dtype=torch.float64)
    for t in (1, 2, 50, 999):
        a, b, abp = s.alphas[t], s.betas[t], s.alpha_bar[t - 1]
        prec = 1 / (1 - abp) + a / b
        mean = (abp.sqrt() * x0 / (1 - abp) + a.sqrt() * x_t / b) / prec
        assert torch.allclose(s.posterior_mean(x0, x_t, t), mean, atol=1e-10)
        assert s.posterior_variance[t].item() == pytest.approx(1 / prec.item(), rel=1e-10)
    # t = 0: the posterior is the point mass at x0
    assert torch.allclose(s.posterior_mean(x0, x_t, 0), x0) and s.posterior_variance[0] == 0


def test_ddpm_step_mean_equals_ho_formula_and_noise() -> None:
    s = NoiseSchedule()
    g = torch.Generator().manual_seed(2)
    x_t = torch.randn(4, 30, 2, generator=g, dtype=torch.float64)
    eps = torch.randn(4, 30, 2, generator=g, dtype=torch.float64)
    for variance, table in (("beta", s.betas), ("posterior", s.posterior_variance)):
        smp = DDPMSampler(s, variance=variance)
        for t in (0, 3, 700):
            out = smp.step(eps, t, x_t, torch.Generator().manual_seed(9)).prev_sample
            mean = (x_t - s.betas[t] / (1 - s.alpha_bar[t]).sqrt() * eps) / s.alphas[t].sqrt()
            z = torch.randn(x_t.shape, generator=torch.Generator().manual_seed(9), dtype=torch.float64)
            expect = mean if t == 0 else mean + table[t].sqrt() * z
            assert torch.allclose(out, expect, atol=1e-10)
    assert DDPMSampler(s).timesteps == list(range(999, -1, -1))


@pytest.mark.parametrize("spacing", ["uniform", "trailing", "quadratic"])
@pytest.mark.parametrize("steps", [1, 2, 5, 20, 30, 50, 1000])
def test_ddim_with_true_noise_returns_x0(spacing: str, steps: int) -> None:
    s = NoiseSchedule()
    g = torch.Generator().manual_seed(3)
    x0 = torch.randn(6, 30, 2, generator=g, dtype=torch.float64) * 3
    eps = torch.randn(6, 30, 2, generator=g, dtype=torch.float64)
    smp = DDIMSampler(s, steps, spacing=spacing)
    assert smp.timesteps == sorted(smp.timesteps, reverse=True) and len(set(smp.timesteps)) == len(smp.timesteps)
    if spacing != "quadratic":
        assert smp.num_steps == steps
    x_start = s.q_sample(x0, smp.timesteps[0], eps)
    calls = []

    def oracle(x_t: torch.Tensor, t: int) -> torch.Tensor:
        calls.append(t)
        return eps

    out = run_sampler(smp, oracle, x_start)
    assert calls == smp.timesteps
    assert torch.allclose(out, x0, atol=1e-9)


def test_ddim_spacings_and_last_step() -> None:
    assert ddim_timesteps(1000, 5, "uniform") == [800, 600, 400, 200, 0]
    assert ddim_timesteps(1000, 5, "trailing") == [999, 799, 599, 399, 199]
    assert ddim_timesteps(1000, 5, "quadratic") == [800, 450, 200, 50, 0]
    s = NoiseSchedule()
    smp = DDIMSampler(s, 5, spacing="trailing")
    x = torch.randn(2, 30, 2, dtype=torch.float64)
    x0_pred = torch.randn(2, 30, 2, dtype=torch.float64)
    # the last step lands on alpha_bar = 1: it returns the x0 prediction itself
    out = DDIMSampler(s, 5, prediction_type="sample", spacing="trailing").step(x0_pred, 199, x, None)
    assert torch.allclose(out.prev_sample, x0_pred)
    assert smp._prev[199] == -1
    with pytest.raises(ValueError):
        ddim_timesteps(1000, 0)
    with pytest.raises(ValueError):
        ddim_timesteps(1000, 5, "leading-ish")


def test_ddim_eta_one_adds_noise_and_is_reproducible() -> None:
    s = NoiseSchedule()
    smp = DDIMSampler(s, 10, eta=1.0)
    x = torch.randn(3, 30, 2)
    e = torch.randn(3, 30, 2)
    a = smp.step(e, 900, x, torch.Generator().manual_seed(0)).prev_sample
    b = smp.step(e, 900, x, torch.Generator().manual_seed(0)).prev_sample
    c = DDIMSampler(s, 10, eta=0.0).step(e, 900, x).prev_sample
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_adm_sampler_runs_exactly_gamma_steps_from_prior() -> None:
    s = NoiseSchedule()
    smp = ADMSampler(s, gamma=5)
    assert smp.timesteps == [4, 3, 2, 1, 0] and not smp.starts_from_noise
    seen = []

    def model(x_t: torch.Tensor, t: int) -> torch.Tensor:
        seen.append((t, x_t.shape))
        return torch.zeros_like(x_t)

    prior = torch.randn(12, 30, 2)
    out = run_sampler(smp, model, prior, torch.Generator().manual_seed(0))
    assert [t for t, _ in seen] == [4, 3, 2, 1, 0] and all(shape == (12, 30, 2) for _, shape in seen)
    # with eps = 0 and tiny betas the prior is barely moved (it stands for x_4, already almost clean)
    assert (out - prior / s.alpha_bar[4].sqrt()).abs().max() < 0.2
    assert make_sampler("adm", s).num_steps == 5
    with pytest.raises(ValueError):
        make_sampler("adm", s, steps=10)
    with pytest.raises(ValueError):
        make_sampler("ddpm", s, steps=10)
    with pytest.raises(ValueError):
        make_sampler("euler", s)


def test_samplers_recover_gaussian_data_with_the_closed_form_denoiser() -> None:
    """x0 ~ N(mu, sd^2) has an exact optimal eps(x_t, t); DDPM-1000 must return that distribution, and
    DDIM must converge to it as its steps grow (few deterministic steps under-disperse)."""
    s = NoiseSchedule(1000)
    mu, sd = 1.5, 0.3

    def eps_opt(x: torch.Tensor, t: int) -> torch.Tensor:
        ab = float(s.alpha_bar[t])
        return math.sqrt(1 - ab) * (x - math.sqrt(ab) * mu) / (ab * sd**2 + 1 - ab)

    g = torch.Generator().manual_seed(0)
    x = torch.randn(20000, dtype=torch.float64, generator=g)
    ddpm = run_sampler(make_sampler("ddpm", s), eps_opt, x.clone(), g)
    assert abs(ddpm.mean().item() - mu) < 0.01 and abs(ddpm.std().item() - sd) < 0.01
    errors = []
    for steps in (5, 20, 50, 250):
        out = run_sampler(make_sampler("ddim", s, steps=steps), eps_opt, x.clone(), g)
        assert abs(out.mean().item() - mu) < 0.02
        errors.append(abs(out.std().item() - sd))
    assert errors == sorted(errors, reverse=True) and errors[0] > 0.1 and errors[-1] < 0.01


def test_clip_bounds_the_x0_estimate_and_leaves_in_range_chains_alone() -> None:
    s = NoiseSchedule(1000)
    g = torch.Generator().manual_seed(3)
    x0 = torch.rand(64, 30, 2, generator=g) * 2 - 1  # inside [-1, 1]
    noise = torch.randn(x0.shape, generator=g)
    true_eps = lambda x, t: s.x0_to_eps(x, t, x0)  # noqa: E731 - the oracle denoiser
    for name in ("ddpm", "ddim"):
        free = make_sampler(name, s, steps=None if name == "ddpm" else 20)
        clipped = make_sampler(name, s, steps=None if name == "ddpm" else 20, clip=1.0)
        start = s.q_sample(x0, free.timesteps[0], noise)
        a = run_sampler(free, true_eps, start.clone(), torch.Generator().manual_seed(0))
        b = run_sampler(clipped, true_eps, start.clone(), torch.Generator().manual_seed(0))
        assert torch.allclose(a, b, atol=1e-5)  # the oracle's x0 is in range: clipping changes nothing
    wild = lambda x, t: torch.full_like(x, -50.0)  # noqa: E731 - an x0 estimate far outside the data
    out = DDIMSampler(s, 10, clip=2.0).step(wild(noise, 900), 900, noise)
    assert out.pred_x0.abs().max() <= 2.0
    with pytest.raises(ValueError, match="clip must be > 0"):
        DDIMSampler(s, 10, clip=0.0)
