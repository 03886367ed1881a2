"""Samplers as small pieces over one :class:`~admbench.models.diffusion.NoiseSchedule`.

Each sampler has ``timesteps`` (descending ints fed to the network) and a diffusers-like
``step(model_output, t, sample, generator) -> StepOutput``; :func:`run_sampler` is the loop. The
network is called once per step on everything at once (all K modes of all actors).

- :class:`DDPMSampler`: ancestral steps t -> t-1 with the posterior mean and variance beta_t (the
  paper's choice, adm-paper.md §7) or the posterior variance beta_tilde_t; no noise at t = 0.
- :class:`DDIMSampler`: any number of steps, eta, 'uniform' (t = i * T // S), 'quadratic' (DDIM
  paper) or 'trailing' spacing; the last step always goes to alpha_bar = 1, i.e. it returns the
  x0 prediction.
- Every sampler can clip its x0 estimate to [-clip, clip] (diffusers' ``clip_sample_range``) before
  using it; DDIM then re-derives eps from the clipped x0, as diffusers does. For the Bayes-optimal
  denoiser this changes nothing when ``clip`` bounds the training targets (E[x0 | x_t] lies in
  their convex hull); for an undertrained one it stops a few wild x0 estimates at high t (where they
  are amplified by 1/sqrt(alpha_bar), ~150 at t = 999) from dragging whole chains to kilometres.
- :class:`ADMSampler`: DDPM restricted to t = gamma-1 .. 0 (gamma = 5), started from the estimated
  prior instead of noise (adm-paper.md reading 5). The priors without a learned estimator
  (:mod:`admbench.models.priors`) run the same sampler from their own x_{gamma-1}.
- :class:`DPMSolverPPSampler`: DPM-Solver++(2M) (Lu et al. 2022, "DPM-Solver++", Algorithm 2: the
  multistep second-order solver of the probability-flow ODE in data-prediction form, written in
  lambda = log(alpha / sigma)), first order at the first step (no history yet) and at the last step,
  which lands on sigma = 0 (h = inf; diffusers' ``lower_order_final`` with ``final_sigmas_type="zero"``).
  Timesteps are the trailing ones (T-1 first), so one step already starts from pure noise.
- Stochastic steps (DDPM/ADM, DDIM with eta > 0) multiply the noise they inject by ``noise_scale``
  (default 1): LED's accelerated sampler scales it by 1e-5, which turns the last few DDPM steps into
  (almost) their posterior means, see docs/models.md.

A sampler's constructor arguments (all but the schedule, which belongs to the model) are its saved
config, as diffusers' ``register_to_config`` makes them: ``sampler.config`` holds them as passed,
defaults filled in, and ``type(sampler)(schedule, **sampler.config)`` rebuilds it. Subclasses get
this without writing anything (``Sampler.__init_subclass__``); tests/test_contract_samplers.py
checks it for every sampler.
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from admbench.models.diffusion import NoiseSchedule


@dataclass
class StepOutput:
    prev_sample: torch.Tensor  # the sample of the next (less noisy) step
    pred_x0: torch.Tensor  # the x0 estimate made at this step


def _noise(like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """N(0, I) like ``like``, drawn on the generator's device (so a CPU generator works for CUDA)."""
    dev = generator.device if generator is not None else like.device
    return torch.randn(like.shape, generator=generator, device=dev, dtype=like.dtype).to(like.device)


def _records_config(init: Callable[..., None]) -> Callable[..., None]:
    """Wrap a sampler ``__init__`` so the outermost call stores its bound arguments as ``self.config``."""
    signature = inspect.signature(init)

    @functools.wraps(init)
    def wrapper(self: Sampler, *args: Any, **kwargs: Any) -> None:
        if "config" not in self.__dict__:  # a subclass's super().__init__ must not overwrite it
            bound = signature.bind(self, *args, **kwargs)
            bound.apply_defaults()
            config: dict[str, Any] = {}
            for k, v in bound.arguments.items():
                kind = signature.parameters[k].kind
                if kind is inspect.Parameter.VAR_KEYWORD:
                    config.update(v)
                elif kind is inspect.Parameter.VAR_POSITIONAL:
                    raise TypeError(f"{type(self).__name__}: *{k} cannot be saved as config; name the arguments")
                elif k not in ("self", "schedule"):
                    config[k] = v
            self.config = config
        init(self, *args, **kwargs)

    return wrapper


class Sampler:
    """Common part: a schedule, the network's parameterisation and the timesteps to visit."""

    name = "sampler"
    starts_from_noise = True
    config: dict[str, Any]  # the constructor's arguments but the schedule (see the module docstring)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "__init__" in cls.__dict__:
            cls.__init__ = _records_config(cls.__init__)  # type: ignore[method-assign]

    def __init__(self, schedule: NoiseSchedule, prediction_type: str = "epsilon", clip: float | None = None,
                 noise_scale: float = 1.0) -> None:
        if clip is not None and not clip > 0:
            raise ValueError(f"clip must be > 0 or None, got {clip}")
        if not noise_scale >= 0:
            raise ValueError(f"noise_scale must be >= 0, got {noise_scale}")
        self.schedule, self.prediction_type, self.clip = schedule, prediction_type, clip
        self.noise_scale = float(noise_scale)
        self.timesteps: list[int] = []

    def split(self, model_output: torch.Tensor, sample: torch.Tensor, t: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(eps, x0) from the network output, x0 clipped (and eps re-derived) when ``clip`` is set."""
        eps, x0 = self.schedule.split_output(model_output, sample, t, self.prediction_type)
        if self.clip is not None:
            x0 = x0.clamp(-self.clip, self.clip)
            eps = self.schedule.x0_to_eps(sample, t, x0)
        return eps, x0

    def initial_sample(self, shape: tuple[int, ...], generator: torch.Generator | None = None,
                       device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32) -> torch.Tensor:
        dev = generator.device if generator is not None else device
        return torch.randn(shape, generator=generator, device=dev, dtype=dtype).to(device)

    def step(self, model_output: torch.Tensor, t: int, sample: torch.Tensor,
             generator: torch.Generator | None = None) -> StepOutput:
        raise NotImplementedError

    @property
    def num_steps(self) -> int:
        return len(self.timesteps)


class DDPMSampler(Sampler):
    """Ancestral DDPM over ``timesteps`` (default all T, descending)."""

    name = "ddpm"

    def __init__(self, schedule: NoiseSchedule, prediction_type: str = "epsilon", variance: str = "beta",
                 timesteps: list[int] | None = None, clip: float | None = None, noise_scale: float = 1.0) -> None:
        super().__init__(schedule, prediction_type, clip, noise_scale)
        if variance not in ("beta", "posterior"):
            raise ValueError(f"unknown DDPM variance {variance!r} (beta or posterior)")
        self.variance = variance
        self.timesteps = list(range(schedule.num_steps - 1, -1, -1)) if timesteps is None else list(timesteps)

    def step(self, model_output: torch.Tensor, t: int, sample: torch.Tensor,
             generator: torch.Generator | None = None) -> StepOutput:
        s = self.schedule
        _, x0 = self.split(model_output, sample, t)
        mean = s.posterior_mean(x0, sample, t)
        if t == 0:
            return StepOutput(mean, x0)
        table = s.betas if self.variance == "beta" else s.posterior_variance
        std = self.noise_scale * math.sqrt(s.at(table, t, sample))
        return StepOutput(mean + std * _noise(sample, generator), x0)


class ADMSampler(DDPMSampler):
    """gamma DDPM steps (network fed t = gamma-1 .. 0) from a prior that stands for x_{gamma-1}."""

    name = "adm"
    starts_from_noise = False

    def __init__(self, schedule: NoiseSchedule, prediction_type: str = "epsilon", gamma: int = 5,
                 variance: str = "beta", clip: float | None = None, noise_scale: float = 1.0) -> None:
        if not 1 <= gamma <= schedule.num_steps:
            raise ValueError(f"gamma must be in 1..{schedule.num_steps}")
        super().__init__(schedule, prediction_type, variance, list(range(gamma - 1, -1, -1)), clip, noise_scale)
        self.gamma = gamma


def ddim_timesteps(num_train: int, num_steps: int, spacing: str = "uniform") -> list[int]:
    """Descending DDIM timesteps. 'uniform': i * (T // S); 'trailing': round(T - i T/S) - 1;
    'quadratic': (linspace(0, sqrt(0.8 T), S)^2) as in the DDIM paper (duplicates merged)."""
    if not 1 <= num_steps <= num_train:
        raise ValueError(f"DDIM steps must be in 1..{num_train}, got {num_steps}")
    if spacing == "uniform":
        ts = [i * (num_train // num_steps) for i in range(num_steps)]
    elif spacing == "trailing":
        ts = [round(num_train - i * num_train / num_steps) - 1 for i in range(num_steps)]
    elif spacing == "quadratic":
        lin = torch.linspace(0, (0.8 * num_train) ** 0.5, num_steps, dtype=torch.float64) ** 2
        ts = sorted({int(v) for v in lin.tolist()})
    else:
        raise ValueError(f"unknown DDIM spacing {spacing!r} (uniform, quadratic or trailing)")
    return sorted(set(ts), reverse=True)


class DDIMSampler(Sampler):
    """DDIM (Song et al.) over a sub-sequence; eta = 0 is deterministic."""

    name = "ddim"

    def __init__(self, schedule: NoiseSchedule, num_steps: int = 50, prediction_type: str = "epsilon",
                 eta: float = 0.0, spacing: str = "uniform", clip: float | None = None,
                 noise_scale: float = 1.0) -> None:
        super().__init__(schedule, prediction_type, clip, noise_scale)
        self.eta, self.spacing = eta, spacing
        self.timesteps = ddim_timesteps(schedule.num_steps, num_steps, spacing)
        self._prev = {t: p for t, p in zip(self.timesteps, self.timesteps[1:] + [-1])}

    def step(self, model_output: torch.Tensor, t: int, sample: torch.Tensor,
             generator: torch.Generator | None = None) -> StepOutput:
        s = self.schedule
        eps, x0 = self.split(model_output, sample, t)
        prev = self._prev[t]
        ab = float(s.alpha_bar[t])
        ab_prev = float(s.alpha_bar[prev]) if prev >= 0 else 1.0
        sigma = self.eta * math.sqrt((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev))
        out = math.sqrt(ab_prev) * x0 + math.sqrt(max(1 - ab_prev - sigma ** 2, 0.0)) * eps
        if self.eta > 0 and prev >= 0:
            out = out + self.noise_scale * sigma * _noise(sample, generator)
        return StepOutput(out, x0)


class DPMSolverPPSampler(Sampler):
    """DPM-Solver++(2M), deterministic, over ``num_steps`` trailing timesteps (any count >= 1).

    With alpha_t = sqrt(alpha_bar_t), sigma_t = sqrt(1 - alpha_bar_t), lambda_t = log(alpha_t / sigma_t),
    h_i = lambda_{t_i} - lambda_{t_{i-1}} and x0_i the data prediction at t_{i-1} (Lu et al. 2022b, eq. 9
    and Algorithm 2):
        first order:  x_{t_i} = (sigma_{t_i} / sigma_{t_{i-1}}) x_{t_{i-1}} - alpha_{t_i} (e^{-h_i} - 1) x0_i
        second order: the same with D_i = (1 + 1/(2 r_i)) x0_i - 1/(2 r_i) x0_{i-1}, r_i = h_{i-1} / h_i.
    The step into sigma = 0 (after t = timesteps[-1]) has h = inf and returns x0_i (first order).
    The solver keeps the previous x0 prediction between calls: a new chain starts when ``step`` sees
    ``timesteps[0]``."""

    name = "dpmsolver++"

    def __init__(self, schedule: NoiseSchedule, num_steps: int = 10, prediction_type: str = "epsilon",
                 clip: float | None = None) -> None:
        super().__init__(schedule, prediction_type, clip)
        self.timesteps = ddim_timesteps(schedule.num_steps, num_steps, "trailing")
        self._prev = {t: p for t, p in zip(self.timesteps, self.timesteps[1:] + [-1])}
        ab = schedule.alpha_bar.tolist()
        self._alpha = {t: math.sqrt(ab[t]) for t in self.timesteps}
        self._sigma = {t: math.sqrt(1 - ab[t]) for t in self.timesteps}
        self._lam = {t: math.log(self._alpha[t] / self._sigma[t]) for t in self.timesteps}
        self._last: tuple[int, torch.Tensor] | None = None  # (t, x0) of the previous step of this chain

    def step(self, model_output: torch.Tensor, t: int, sample: torch.Tensor,
             generator: torch.Generator | None = None) -> StepOutput:
        _, x0 = self.split(model_output, sample, t)
        if t == self.timesteps[0]:
            self._last = None
        prev = self._prev[t]
        if prev < 0:  # into sigma = 0: x0 itself
            self._last = None
            return StepOutput(x0, x0)
        h = self._lam[prev] - self._lam[t]
        d = x0
        if self._last is not None:
            t_last, x0_last = self._last
            r = (self._lam[t] - self._lam[t_last]) / h
            d = (1 + 0.5 / r) * x0 - (0.5 / r) * x0_last
        self._last = (t, x0)
        out = (self._sigma[prev] / self._sigma[t]) * sample - self._alpha[prev] * math.expm1(-h) * d
        return StepOutput(out, x0)


def run_sampler(sampler: Sampler, model_fn: Callable[[torch.Tensor, int], torch.Tensor], sample: torch.Tensor,
                generator: torch.Generator | None = None) -> torch.Tensor:
    """Denoise ``sample`` through all of ``sampler.timesteps``; ``model_fn(x_t, t)`` is called once
    per step on the whole tensor. Returns the final sample (x0)."""
    for t in sampler.timesteps:
        sample = sampler.step(model_fn(sample, t), t, sample, generator).prev_sample
    return sample


SAMPLER_NAMES = ("ddpm", "ddim", "ddim-trailing", "dpmsolver++", "adm")


def make_sampler(name: str, schedule: NoiseSchedule, prediction_type: str = "epsilon", steps: int | None = None,
                 gamma: int = 5, eta: float = 0.0, spacing: str = "uniform", variance: str = "beta",
                 clip: float | None = None, noise_scale: float = 1.0) -> Sampler:
    """Build a sampler by name: 'ddpm' (steps must be None or T), 'ddim' (steps default 50, ``spacing``),
    'ddim-trailing' (DDIM with trailing spacing whatever ``spacing`` says), 'dpmsolver++' (2M, steps
    default 10), 'adm' (steps must be None or gamma)."""
    if name == "ddpm":
        if steps not in (None, schedule.num_steps):
            raise ValueError(f"DDPM runs all {schedule.num_steps} steps (got steps={steps}); use ddim for fewer")
        return DDPMSampler(schedule, prediction_type, variance, clip=clip, noise_scale=noise_scale)
    if name in ("ddim", "ddim-trailing"):
        spacing = "trailing" if name == "ddim-trailing" else spacing
        return DDIMSampler(schedule, 50 if steps is None else steps, prediction_type, eta, spacing, clip, noise_scale)
    if name == "dpmsolver++":
        return DPMSolverPPSampler(schedule, 10 if steps is None else steps, prediction_type, clip)
    if name == "adm":
        if steps not in (None, gamma):
            raise ValueError(f"the ADM sampler runs exactly gamma={gamma} steps (got steps={steps})")
        return ADMSampler(schedule, prediction_type, gamma, variance, clip, noise_scale)
    raise ValueError(f"unknown sampler {name!r} ({', '.join(SAMPLER_NAMES)})")
