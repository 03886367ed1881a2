"""The diffusion schedule: one object holding betas and everything derived from them.

Index convention (diffusers'): step t = 0 .. T-1, ``alpha_bar[t] = prod_{s<=t} (1 - beta_s)``, and
``q_sample(x0, t, eps) = sqrt(alpha_bar[t]) x0 + sqrt(1 - alpha_bar[t]) eps``. A denoising step at t
produces the sample of step t-1, and the step at t = 0 produces the clean x0 (``alpha_bar[-1] = 1``).
ADM's prior "A_gamma" (gamma = 5) is therefore the sample the network sees at t = 4, and its five
DDPM steps feed the network t = 4, 3, 2, 1, 0 (adm-paper.md reading 5).

All tables are float64 (exactness of the identities); :meth:`at` gathers them as the caller's dtype.

Trajectory normalisation: the diffusion runs on local-frame future offsets divided by a fixed
scale (``trajectory_scale`` metres). The zoo default is 1 m, chosen on train scenes against 10 m. With
10 m, 3 s futures (mostly under 40 m) sit in a few units, comparable with N(0, I), but the
beta-noise of ADM's last steps is 10x larger in metres. On the demo city's train scenes, 1 m gave
ADM-5 minFDE 4.31 m against 4.79 m and forecasts 5x smoother (docs/models.md, "End of the chain").
The AV2 demo and reproduce profiles pin 10 m, the scale of their committed runs; the AV1 demo
diffuses in metres.
"""

from __future__ import annotations

import math

import torch


def _sqrt(x: torch.Tensor | float) -> torch.Tensor | float:
    return x.sqrt() if torch.is_tensor(x) else math.sqrt(x)


class NoiseSchedule:
    """Betas ('linear' 1e-4..0.02 by default, or 'cosine'), alphas, alpha_bar and the DDPM algebra."""

    def __init__(self, num_steps: int = 1000, kind: str = "linear", beta_start: float = 1e-4,
                 beta_end: float = 0.02) -> None:
        if num_steps < 1:
            raise ValueError("num_steps must be >= 1")
        self.num_steps, self.kind = num_steps, kind
        if kind == "linear":
            betas = torch.linspace(beta_start, beta_end, num_steps, dtype=torch.float64)
        elif kind == "cosine":  # Nichol & Dhariwal (2021), s = 0.008, betas capped at 0.999
            s = 0.008
            t = torch.arange(num_steps + 1, dtype=torch.float64) / num_steps
            f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
            betas = (1 - f[1:] / f[:-1]).clamp(max=0.999)
        else:
            raise ValueError(f"unknown beta schedule {kind!r} (linear or cosine)")
        self.betas = betas
        self.alphas = 1.0 - betas
        self.alpha_bar = torch.cumprod(self.alphas, 0)
        self.alpha_bar_prev = torch.cat([torch.ones(1, dtype=torch.float64), self.alpha_bar[:-1]])
        # q(x_{t-1} | x_t, x0) = N(c0 x0 + ct x_t, beta_tilde)
        self.posterior_variance = betas * (1 - self.alpha_bar_prev) / (1 - self.alpha_bar)
        self.posterior_coef_x0 = betas * self.alpha_bar_prev.sqrt() / (1 - self.alpha_bar)
        self.posterior_coef_xt = (1 - self.alpha_bar_prev) * self.alphas.sqrt() / (1 - self.alpha_bar)
        self._cache: dict[tuple[int, torch.device, torch.dtype], torch.Tensor] = {}

    def at(self, table: torch.Tensor, t: torch.Tensor | int, like: torch.Tensor) -> torch.Tensor | float:
        """table[t]: a Python float for an int t (samplers: no host-to-device copy per step), else a
        tensor of ``like``'s dtype/device shaped to broadcast over like's trailing dims."""
        if not torch.is_tensor(t):
            return float(table[int(t)])
        key = (id(table), like.device, like.dtype)
        cached = self._cache.get(key)
        if cached is None:
            cached = self._cache[key] = table.to(device=like.device, dtype=like.dtype)
        value = cached[t.to(like.device).long()]
        return value.reshape(value.shape + (1,) * (like.dim() - value.dim()))

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor | int, noise: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(ab_t) x0 + sqrt(1 - ab_t) noise (t broadcast over x0's leading dims)."""
        ab = self.at(self.alpha_bar, t, x0)
        return _sqrt(ab) * x0 + _sqrt(1 - ab) * noise

    def eps_to_x0(self, x_t: torch.Tensor, t: torch.Tensor | int, eps: torch.Tensor) -> torch.Tensor:
        ab = self.at(self.alpha_bar, t, x_t)
        return (x_t - _sqrt(1 - ab) * eps) / _sqrt(ab)

    def x0_to_eps(self, x_t: torch.Tensor, t: torch.Tensor | int, x0: torch.Tensor) -> torch.Tensor:
        ab = self.at(self.alpha_bar, t, x_t)
        return (x_t - _sqrt(ab) * x0) / _sqrt(1 - ab)

    def posterior_mean(self, x0: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor | int) -> torch.Tensor:
        return self.at(self.posterior_coef_x0, t, x_t) * x0 + self.at(self.posterior_coef_xt, t, x_t) * x_t

    def posterior_var(self, t: torch.Tensor | int, like: torch.Tensor) -> torch.Tensor | float:
        return self.at(self.posterior_variance, t, like)

    def split_output(self, model_output: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor | int,
                     prediction_type: str) -> tuple[torch.Tensor, torch.Tensor]:
        """(eps, x0) from a network output of either parameterisation."""
        if prediction_type == "epsilon":
            return model_output, self.eps_to_x0(x_t, t, model_output)
        if prediction_type == "sample":
            return self.x0_to_eps(x_t, t, model_output), model_output
        raise ValueError(f"unknown prediction_type {prediction_type!r} (epsilon or sample)")
