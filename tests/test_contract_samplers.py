"""The contract every diffusion sampler keeps, after diffusers' ``SchedulerCommonTest``: one base
class of tests, subclassed once per sampler.

What a sampler promises (admbench.models.samplers): descending distinct ``timesteps`` inside the
schedule; ``step(model_output, t, sample, generator)`` returning a ``StepOutput`` whose
``prev_sample`` and ``pred_x0`` have the sample's shape, dtype and device; the same output for the
same generator seed (and, when it draws no noise, for any seed), chain after chain from one
instance (a multistep sampler resets its history at the first timestep); its constructor arguments as its
saved ``config`` (``type(s)(schedule, **s.config)`` rebuilds it, JSON round trip included); a
name that ``make_sampler`` knows; and two answers that are exact for Gaussian data:

- point-mass data: with the oracle denoiser (its x0 estimate is always the true x0) every
  sampler ends exactly on x0, whatever its steps, spacing or noise;
- x0 ~ N(mu, sd^2) with the closed-form optimal denoiser, started from the exact marginal
  q(x_t0) at the sampler's first timestep: at its ``converged`` setting (many steps) the
  sampler returns N(mu, sd^2) within 0.01 in mean and std. (Few deterministic steps
  under-disperse, a property of the method; the per-step-count tolerances live beside each
  sampler's own tests, e.g. tests/test_models_diffusion.py.)

Adding a sampler (say ``DPMSolverPPSampler`` in samplers.py) takes a subclass here::

    class TestDPMSolverPP(SamplerContract):
        sampler_class = DPMSolverPPSampler
        cases = [Case({"num_steps": 5}), Case({"num_steps": 2})]
        converged = {"num_steps": 50}

``cases`` are constructor keyword arguments besides the schedule (``stochastic`` says whether the
sampler draws noise in that setting); ``test_every_sampler_has_a_contract`` fails until a new
subclass of ``Sampler`` has its contract class.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import pytest
import torch

from admbench.models import samplers as samplers_module
from admbench.models.diffusion import NoiseSchedule
from admbench.models.samplers import (
    ADMSampler,
    DDIMSampler,
    DDPMSampler,
    DPMSolverPPSampler,
    Sampler,
    StepOutput,
    make_sampler,
    run_sampler,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SCHEDULE = NoiseSchedule(1000)  # the paper's: the exact answers are checked on it
FAST = NoiseSchedule(100)  # the interface checks visit every timestep; 100 keeps DDPM's chain short


@dataclass(frozen=True)
class Case:
    """One setting of a sampler: constructor kwargs (besides the schedule) and whether it draws noise."""

    kwargs: dict[str, Any]
    stochastic: bool = True

    def __str__(self) -> str:
        return ",".join(f"{k}={v}" for k, v in self.kwargs.items()) or "defaults"


def _oracle(x0: torch.Tensor, schedule: NoiseSchedule):  # noqa: ANN202
    """The model output of a denoiser that knows x0: the eps that x_t and x0 imply."""
    return lambda x_t, t: schedule.x0_to_eps(x_t, t, x0)


def _start(sampler: Sampler, x0: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """x at the sampler's first timestep, drawn from q(x_t | x0) (for ADM: the prior stands for it)."""
    noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype)
    return sampler.schedule.q_sample(x0, sampler.timesteps[0], noise)


class SamplerContract:
    """Base class: subclasses set ``sampler_class``, ``cases`` and ``converged``."""

    sampler_class: ClassVar[type[Sampler]]
    cases: ClassVar[list[Case]]
    converged: ClassVar[dict[str, Any]]

    def make(self, case: Case, schedule: NoiseSchedule = FAST) -> Sampler:
        return self.sampler_class(schedule, **case.kwargs)

    # -- interface --------------------------------------------------------------------------------

    def test_timesteps_descend_inside_the_schedule(self) -> None:
        for case in self.cases:
            s = self.make(case)
            ts = s.timesteps
            assert ts and all(type(t) is int for t in ts), case
            assert ts == sorted(set(ts), reverse=True), case
            assert 0 <= ts[-1] and ts[0] < FAST.num_steps, case
            assert s.num_steps == len(ts), case

    @pytest.mark.parametrize("shape,dtype", [((7, 30, 2), torch.float32), ((2, 3, 30, 2), torch.float64)])
    def test_step_keeps_shape_dtype_device(self, shape: tuple[int, ...], dtype: torch.dtype) -> None:
        for case in self.cases:
            s = self.make(case)
            g = torch.Generator().manual_seed(0)
            x = torch.randn(shape, generator=g, dtype=dtype)
            for t in s.timesteps:  # every timestep, in order, as run_sampler visits them
                out = s.step(torch.randn(shape, generator=g, dtype=dtype), t, x, g)
                assert isinstance(out, StepOutput), case
                for name in ("prev_sample", "pred_x0"):
                    v = getattr(out, name)
                    assert v.shape == x.shape and v.dtype == dtype and v.device == x.device, (case, name, t)
                    assert torch.isfinite(v).all(), (case, name, t)
                x = out.prev_sample

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
    def test_step_on_cuda_with_a_cpu_generator(self) -> None:
        for case in self.cases:
            s = self.make(case)
            x = torch.randn(4, 30, 2)
            e = torch.randn(4, 30, 2)
            t = s.timesteps[0]
            cpu = s.step(e, t, x, torch.Generator().manual_seed(1)).prev_sample
            gpu = s.step(e.cuda(), t, x.cuda(), torch.Generator().manual_seed(1)).prev_sample
            assert gpu.device.type == "cuda", case
            torch.testing.assert_close(gpu.cpu(), cpu, rtol=1e-5, atol=1e-5)

    # -- determinism ------------------------------------------------------------------------------

    def test_same_seed_same_chain(self) -> None:
        x0 = torch.randn(5, 30, 2, generator=torch.Generator().manual_seed(2))
        model = lambda x, t: 0.5 * x + 0.01 * t  # noqa: E731 - any deterministic network
        for case in self.cases:
            s = self.make(case)
            runs = [run_sampler(s, model, x0.clone(), torch.Generator().manual_seed(seed)) for seed in (7, 7, 8)]
            assert torch.equal(runs[0], runs[1]), case
            assert torch.equal(runs[0], runs[2]) is not case.stochastic, case  # noise only where declared

    def test_global_rng_when_no_generator(self) -> None:
        x = torch.randn(3, 30, 2, generator=torch.Generator().manual_seed(3))
        for case in self.cases:
            s = self.make(case)
            outs = []
            for _ in range(2):
                torch.manual_seed(11)
                outs.append(s.step(torch.zeros_like(x), s.timesteps[0], x).prev_sample)
            assert torch.equal(outs[0], outs[1]), case

    # -- config -----------------------------------------------------------------------------------

    def test_config_is_the_constructor_arguments_and_round_trips(self) -> None:
        import inspect

        params = [p for p in inspect.signature(self.sampler_class.__init__).parameters if p not in ("self", "schedule")]
        x = torch.randn(4, 30, 2, generator=torch.Generator().manual_seed(4))
        model = lambda x, t: 0.3 * x  # noqa: E731
        for case in self.cases:
            s = self.make(case)
            assert list(s.config) == params, case  # every argument saved, defaults filled in
            assert all(s.config[k] == v for k, v in case.kwargs.items()), case
            saved = json.loads(json.dumps(s.config))
            again = self.sampler_class(FAST, **saved)
            assert again.config == s.config and again.timesteps == s.timesteps, case
            a = run_sampler(s, model, x.clone(), torch.Generator().manual_seed(5))
            b = run_sampler(again, model, x.clone(), torch.Generator().manual_seed(5))
            assert torch.equal(a, b), case

    def test_make_sampler_knows_the_name(self) -> None:
        assert isinstance(make_sampler(self.sampler_class.name, FAST), self.sampler_class)

    # -- exact answers for Gaussian data --------------------------------------------------------

    def test_point_mass_data_ends_exactly_on_x0(self) -> None:
        g = torch.Generator().manual_seed(6)
        x0 = (torch.rand(6, 30, 2, generator=g, dtype=torch.float64) * 2 - 1) * 3  # inside every case's clip
        for case in self.cases:
            s = self.make(case)  # exact on any schedule
            out = run_sampler(s, _oracle(x0, FAST), _start(s, x0, g), g)
            torch.testing.assert_close(out, x0, rtol=0, atol=1e-9, msg=str(case))

    def test_gaussian_data_recovered_at_the_converged_setting(self) -> None:
        mu, sd, n = 1.5, 0.3, 20000

        def eps_opt(x: torch.Tensor, t: int) -> torch.Tensor:  # E[eps | x_t] for x0 ~ N(mu, sd^2)
            ab = float(SCHEDULE.alpha_bar[t])
            return math.sqrt(1 - ab) * (x - math.sqrt(ab) * mu) / (ab * sd**2 + 1 - ab)

        s = self.sampler_class(SCHEDULE, **self.converged)
        g = torch.Generator().manual_seed(0)
        ab0 = float(SCHEDULE.alpha_bar[s.timesteps[0]])  # the exact marginal q(x_t0)
        x = math.sqrt(ab0) * mu + math.sqrt(ab0 * sd**2 + 1 - ab0) * torch.randn(n, dtype=torch.float64, generator=g)
        out = run_sampler(s, eps_opt, x, g)
        assert abs(out.mean().item() - mu) < 0.01 and abs(out.std().item() - sd) < 0.01, (out.mean(), out.std())


class TestDDPM(SamplerContract):
    sampler_class = DDPMSampler
    cases = [Case({}), Case({"variance": "posterior"}), Case({"timesteps": [40, 20, 3, 0]}), Case({"clip": 5.0}),
             Case({"noise_scale": 1e-5}), Case({"noise_scale": 0.0}, stochastic=False)]
    converged: ClassVar[dict[str, Any]] = {}


class TestDDIM(SamplerContract):
    sampler_class = DDIMSampler
    cases = [Case({"num_steps": n, "spacing": sp}, stochastic=False)
             for n in (1, 5) for sp in ("uniform", "trailing", "quadratic")]
    cases += [Case({"num_steps": 10, "eta": 1.0}), Case({"num_steps": 20, "eta": 0.5, "spacing": "trailing"}),
              Case({"num_steps": 5, "clip": 5.0}, stochastic=False)]
    converged = {"num_steps": 1000}


class TestADM(SamplerContract):
    sampler_class = ADMSampler
    cases = [Case({}), Case({"gamma": 1}, stochastic=False), Case({"gamma": 20, "variance": "posterior"}),
             Case({"noise_scale": 1e-5})]
    converged: ClassVar[dict[str, Any]] = {}


class TestDPMSolverPP(SamplerContract):
    sampler_class = DPMSolverPPSampler
    cases = [Case({"num_steps": n}, stochastic=False) for n in (1, 2, 5, 10)]
    cases += [Case({"num_steps": 5, "clip": 5.0}, stochastic=False), Case({"num_steps": 37}, stochastic=False)]
    converged = {"num_steps": 100}


def _all_subclasses(cls: type) -> set[type]:
    return {c for s in cls.__subclasses__() for c in (s, *_all_subclasses(s))}


def test_every_sampler_has_a_contract() -> None:
    """A new sampler class in admbench.models.samplers needs its SamplerContract subclass above."""
    mine = {c for c in _all_subclasses(Sampler) if c.__module__ == samplers_module.__name__}
    covered = {c.sampler_class for c in _all_subclasses(SamplerContract)}
    assert mine - covered == set(), f"add a SamplerContract subclass for {sorted(c.__name__ for c in mine - covered)}"
