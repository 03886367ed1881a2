"""Motion pattern estimators: the prior ADM's 5 denoising steps start from.

:class:`MotionEstimator` (adm-paper.md §7, LED's initializer, readings 4 and 10): each module is
g_enc (Linear -> LN -> ReLU) followed by g_dec (an MLP):
  mu = g_dec(g_enc(phi)) [30, 2];  sigma = g_enc(phi) -> Linear -> [1] (a log-variance);
  offsets = g_dec(g_enc(phi ⊕ sigma)) [K, 30, 2];
  prior = mu + exp(sigma / 2) * offsets / std_K(offsets)
where std_K is the std over the K modes averaged over steps and coordinates (one scalar per actor,
LED's normalisation). Everything is in the denoiser's normalised trajectory space.

:class:`MLPEstimator` (Table 3's "MLP (HiVT decoder inserted)", ~230k parameters): HiVT's decoder
shape, one MLP per mode from phi ⊕ a learned mode embedding straight to the K prior trajectories.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from admbench.models.layers import init_weights, mlp
from admbench.scene.contract import NUM_FUTURE


@dataclass
class EstimatorOutput:
    prior: torch.Tensor  # [A, K, 30, 2], normalised space
    mean: torch.Tensor | None = None  # [A, 30, 2]
    log_var: torch.Tensor | None = None  # [A]


def _enc(in_dim: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, out_dim), nn.LayerNorm(out_dim), nn.ReLU(inplace=True))


class MotionEstimator(nn.Module):
    def __init__(self, dim: int, num_modes: int, enc_width: int = 256, dec_width: int = 664,
                 num_future: int = NUM_FUTURE) -> None:
        super().__init__()
        self.num_modes, self.num_future = num_modes, num_future
        out = num_future * 2
        self.mean_enc = _enc(dim, enc_width)
        self.mean_dec = mlp([enc_width, dec_width, dec_width, out])
        self.var_enc = _enc(dim, enc_width)
        self.var_out = nn.Linear(enc_width, 1)
        self.offset_enc = _enc(dim + 1, enc_width)
        self.offset_dec = mlp([enc_width, dec_width, dec_width, num_modes * out])
        self.apply(init_weights)

    def forward(self, phi: torch.Tensor) -> EstimatorOutput:
        a, k = phi.shape[0], self.num_modes
        mean = self.mean_dec(self.mean_enc(phi)).view(a, self.num_future, 2)
        log_var = self.var_out(self.var_enc(phi))  # [A, 1]
        offsets = self.offset_dec(self.offset_enc(torch.cat([phi, log_var], -1))).view(a, k, self.num_future, 2)
        if k > 1:
            offsets = offsets / offsets.std(dim=1).mean(dim=(1, 2)).clamp_min(1e-6)[:, None, None, None]
        prior = mean[:, None] + torch.exp(log_var / 2)[:, :, None, None] * offsets
        return EstimatorOutput(prior=prior, mean=mean, log_var=log_var[:, 0])


class MLPEstimator(nn.Module):
    def __init__(self, dim: int, num_modes: int, width: int = 344, num_future: int = NUM_FUTURE) -> None:
        super().__init__()
        self.num_modes, self.num_future = num_modes, num_future
        self.mode_embed = nn.Parameter(torch.empty(num_modes, dim))
        self.net = mlp([2 * dim, width, width, num_future * 2])
        self.apply(init_weights)
        nn.init.normal_(self.mode_embed, std=0.02)

    def forward(self, phi: torch.Tensor) -> EstimatorOutput:
        a, k, d = phi.shape[0], self.num_modes, phi.shape[1]
        h = torch.cat([phi[:, None].expand(a, k, d), self.mode_embed[None].expand(a, k, d)], dim=-1)
        return EstimatorOutput(prior=self.net(h).view(a, k, self.num_future, 2))
