"""DPM-Solver++(2M), DDIM with trailing spacing and the injected-noise scale, against exact answers.

Gaussian data x0 ~ N(mu, sd^2) has a closed-form optimal denoiser, and its probability-flow ODE a
closed-form flow map: the standardised coordinate (x_t - sqrt(ab_t) mu) / sqrt(ab_t sd^2 + 1 - ab_t)
is constant along the ODE, so a deterministic sampler started at x_T must return
mu + sd * (x_T - sqrt(ab_T) mu) / sqrt(ab_T sd^2 + 1 - ab_T) for *every* sample, not only in
distribution. The tolerances below are the measured worst-case errors over 20000 samples (rounded
up by ~5%), one per step count; a solver bug (a wrong coefficient, a lost history term) moves them
by orders of magnitude.
"""

from __future__ import annotations

import math

import pytest
import torch

from admbench.models.diffusion import NoiseSchedule
from admbench.models.samplers import DDPMSampler, DPMSolverPPSampler, make_sampler, run_sampler

pytestmark = pytest.mark.usefixtures("one_torch_thread")

MU, SD = 1.5, 0.3
# max |x0 - exact flow map| over 20000 samples, linear betas 1e-4..0.02, T = 1000 (measured)
DPM_TOL = {1: 1.30, 2: 1.20, 5: 0.82, 10: 0.47, 20: 0.185, 50: 0.022, 100: 0.0014}
DDIM_TRAILING_TOL = {1: 1.30, 2: 1.20, 5: 0.83, 10: 0.52, 20: 0.28, 50: 0.12, 100: 0.062}


def _gaussian_case() -> tuple[NoiseSchedule, object, torch.Tensor]:
    s = NoiseSchedule(1000)

    def eps_opt(x: torch.Tensor, t: int) -> torch.Tensor:
        ab = float(s.alpha_bar[t])
        return math.sqrt(1 - ab) * (x - math.sqrt(ab) * MU) / (ab * SD**2 + 1 - ab)

    x = torch.randn(20000, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    return s, eps_opt, x


def _flow_map(s: NoiseSchedule, t: int, x: torch.Tensor) -> torch.Tensor:
    ab = float(s.alpha_bar[t])
    return MU + SD * (x - math.sqrt(ab) * MU) / math.sqrt(ab * SD**2 + 1 - ab)


def _errors(name: str, steps_list: list[int]) -> dict[int, float]:
    s, eps_opt, x = _gaussian_case()
    out = {}
    for steps in steps_list:
        smp = make_sampler(name, s, steps=steps)
        assert smp.num_steps == steps and smp.timesteps[0] == 999  # trailing: the first step starts at T-1
        got = run_sampler(smp, eps_opt, x.clone())
        out[steps] = (got - _flow_map(s, smp.timesteps[0], x)).abs().max().item()
    return out


def test_dpmsolver_converges_to_the_exact_flow_map_at_second_order() -> None:
    err = _errors("dpmsolver++", list(DPM_TOL))
    for steps, tol in DPM_TOL.items():
        assert err[steps] < tol, (steps, err[steps], tol)
    assert list(err.values()) == sorted(err.values(), reverse=True)
    # second order: from 50 to 100 steps the error falls far more than the 2x of a first-order solver
    assert err[50] / err[100] > 4


def test_ddim_trailing_converges_at_first_order_and_dpmsolver_beats_it() -> None:
    ddim = _errors("ddim-trailing", list(DDIM_TRAILING_TOL))
    for steps, tol in DDIM_TRAILING_TOL.items():
        assert ddim[steps] < tol, (steps, ddim[steps], tol)
    assert 1.6 < ddim[50] / ddim[100] < 2.4  # first order
    dpm = _errors("dpmsolver++", [10, 20, 50, 100])
    assert all(dpm[n] < ddim[n] for n in dpm)


@pytest.mark.parametrize("steps", [1, 2, 3, 5, 10, 37])
def test_dpmsolver_with_the_true_noise_returns_x0(steps: int) -> None:
    """With the noise of one fixed x0 every data prediction is that x0 and both orders are exact."""
    s = NoiseSchedule()
    g = torch.Generator().manual_seed(3)
    x0 = torch.randn(6, 30, 2, generator=g, dtype=torch.float64) * 3
    eps = torch.randn(6, 30, 2, generator=g, dtype=torch.float64)
    smp = DPMSolverPPSampler(s, steps)
    calls: list[int] = []

    def oracle(x_t: torch.Tensor, t: int) -> torch.Tensor:
        calls.append(t)
        return eps

    out = run_sampler(smp, oracle, s.q_sample(x0, smp.timesteps[0], eps))
    assert calls == smp.timesteps and len(calls) == steps
    assert torch.allclose(out, x0, atol=1e-9)


def test_dpmsolver_second_order_term_matches_algorithm_2_by_hand() -> None:
    """Two steps written out from the paper's formulas (Lu et al. 2022b, Algorithm 2), checked
    against the sampler on a denoiser whose x0 prediction changes between steps."""
    s = NoiseSchedule()
    smp = DPMSolverPPSampler(s, 3, prediction_type="sample")
    t0, t1, t2 = smp.timesteps
    ab = s.alpha_bar.tolist()
    al = {t: math.sqrt(ab[t]) for t in (t0, t1, t2)}
    sg = {t: math.sqrt(1 - ab[t]) for t in (t0, t1, t2)}
    lam = {t: math.log(al[t] / sg[t]) for t in (t0, t1, t2)}
    g = torch.Generator().manual_seed(5)
    x = torch.randn(4, 30, 2, generator=g, dtype=torch.float64)
    d0, d1 = torch.randn(2, 4, 30, 2, generator=g, dtype=torch.float64)
    x1 = smp.step(d0, t0, x).prev_sample
    h1 = lam[t1] - lam[t0]
    assert torch.allclose(x1, sg[t1] / sg[t0] * x - al[t1] * (math.exp(-h1) - 1) * d0, atol=1e-12)
    x2 = smp.step(d1, t1, x1).prev_sample
    h2 = lam[t2] - lam[t1]
    r = h1 / h2
    dd = (1 + 1 / (2 * r)) * d1 - 1 / (2 * r) * d0
    assert torch.allclose(x2, sg[t2] / sg[t1] * x1 - al[t2] * (math.exp(-h2) - 1) * dd, atol=1e-12)
    assert torch.equal(smp.step(d1, t2, x2).prev_sample, d1)  # the last step lands on sigma = 0
    # a new chain (timesteps[0] again) forgets the old history: same input, same first step
    assert torch.allclose(smp.step(d0, t0, x).prev_sample, x1)


def test_noise_scale_scales_only_the_injected_noise() -> None:
    s = NoiseSchedule()
    g = torch.Generator().manual_seed(2)
    x_t = torch.randn(4, 30, 2, generator=g, dtype=torch.float64)
    eps = torch.randn(4, 30, 2, generator=g, dtype=torch.float64)
    for t in (0, 1, 4, 600):
        full = DDPMSampler(s).step(eps, t, x_t, torch.Generator().manual_seed(9)).prev_sample
        mean = DDPMSampler(s, noise_scale=0.0).step(eps, t, x_t, torch.Generator().manual_seed(9)).prev_sample
        led = DDPMSampler(s, noise_scale=1e-5).step(eps, t, x_t, torch.Generator().manual_seed(9)).prev_sample
        assert torch.allclose(led - mean, 1e-5 * (full - mean), atol=1e-15)
        assert torch.allclose(mean, s.posterior_mean(s.eps_to_x0(x_t, t, eps), x_t, t))
    adm = make_sampler("adm", s, noise_scale=1e-5)
    assert adm.noise_scale == 1e-5 and make_sampler("ddim", s, eta=1.0, noise_scale=0.5).noise_scale == 0.5
    with pytest.raises(ValueError, match="noise_scale"):
        DDPMSampler(s, noise_scale=-1.0)


def test_noise_scale_one_keeps_ddpm_exact_on_gaussian_data_and_zero_under_disperses() -> None:
    """DDPM-1000 with the full noise returns N(mu, sd^2); without it (posterior means only) the chain
    is no longer a sampler of the data distribution: it collapses towards the mean."""
    s, eps_opt, x = _gaussian_case()
    full = run_sampler(make_sampler("ddpm", s), eps_opt, x.clone(), torch.Generator().manual_seed(1))
    assert abs(full.mean().item() - MU) < 0.01 and abs(full.std().item() - SD) < 0.01
    quiet = run_sampler(make_sampler("ddpm", s, noise_scale=1e-5), eps_opt, x.clone(), torch.Generator().manual_seed(1))
    assert quiet.std().item() < 0.5 * SD


def test_the_cli_sampler_choices_are_the_models_samplers() -> None:
    """inference.options writes its sampler names out (no torch at CLI build time): they must agree."""
    from admbench.inference.options import SAMPLERS
    from admbench.models.samplers import SAMPLER_NAMES

    assert set(SAMPLERS) == {*SAMPLER_NAMES, "student"}
