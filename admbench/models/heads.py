"""Output heads: mode probabilities and the Laplace scale (ADM), and HiVT's one-pass decoder.

ADM (adm-paper.md §7, reading 9): both heads read D_L ⊕ g_proj(D_G); P = g_prob(.) are logits
over K modes and b = g_laplace(.) is one [30, 2] scale per actor, shared by all K modes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from admbench.models.layers import init_weights, mlp
from admbench.scene.contract import NUM_FUTURE

MIN_SCALE = 1e-3


def positive_scale(x: torch.Tensor) -> torch.Tensor:
    """HiVT's scale activation: ELU + 1 + 1e-3 (strictly positive, smooth)."""
    return F.elu(x, alpha=1.0) + 1.0 + MIN_SCALE


class ModeHeads(nn.Module):
    """g_proj, g_prob (logits [N, K]) and g_laplace (scale [N, 30, 2], metres)."""

    def __init__(self, dim: int, num_modes: int, num_future: int = NUM_FUTURE) -> None:
        super().__init__()
        self.num_future = num_future
        self.proj = nn.Linear(dim, dim)
        self.prob = mlp([2 * dim, dim, num_modes])
        self.laplace = mlp([2 * dim, dim, num_future * 2])
        self.apply(init_weights)

    def features(self, local: torch.Tensor, global_: torch.Tensor) -> torch.Tensor:
        return torch.cat([local, self.proj(global_)], dim=-1)

    def logits(self, feats: torch.Tensor) -> torch.Tensor:
        return self.prob(feats)

    def scale(self, feats: torch.Tensor) -> torch.Tensor:
        return positive_scale(self.laplace(feats)).view(-1, self.num_future, 2)


class HiVTDecoder(nn.Module):
    """HiVT's MLP decoder: global -> K mode embeddings, loc/scale per mode, pi logits."""

    def __init__(self, dim: int, num_modes: int, num_future: int = NUM_FUTURE) -> None:
        super().__init__()
        self.dim, self.num_modes, self.num_future = dim, num_modes, num_future
        self.multihead_proj = nn.Linear(dim, num_modes * dim)
        self.aggr_embed = nn.Sequential(nn.Linear(2 * dim, dim), nn.LayerNorm(dim), nn.ReLU(inplace=True))
        self.loc = mlp([dim, dim, num_future * 2])
        self.scale = mlp([dim, dim, num_future * 2])
        self.pi = mlp([2 * dim, dim, dim, 1])
        self.apply(init_weights)

    def forward(self, local: torch.Tensor, global_: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """loc [N, K, 30, 2], scale [N, K, 30, 2], pi logits [N, K]."""
        n, k, d = local.shape[0], self.num_modes, self.dim
        modes = self.multihead_proj(global_).view(n, k, d)
        loc_local = local[:, None].expand(n, k, d)
        pi = self.pi(torch.cat([loc_local, modes], dim=-1)).squeeze(-1)
        h = self.aggr_embed(torch.cat([modes, loc_local], dim=-1))
        loc = self.loc(h).view(n, k, self.num_future, 2)
        scale = positive_scale(self.scale(h)).view(n, k, self.num_future, 2)
        return loc, scale, pi
