"""Output heads: mode probabilities and the Laplace scale (ADM), and HiVT's one-pass decoder.

ADM (adm-paper.md §7, reading 9): both heads read D_L ⊕ g_proj(D_G); P = g_prob(.) are logits
over K modes and b = g_laplace(.) is one [30, 2] scale per actor, shared by all K modes.

``ranking = "trajectory"`` replaces g_prob by :class:`TrajectoryScorer`, which scores each mode
from the actor's features *and that mode's own trajectory*. The paper's g_prob sees only the
actor, so with a frozen encoder whose features barely vary across actors it learns one ranking
for every actor (docs/training.md, "Why the first forecast was bad").
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from admbench.models.layers import init_weights, mlp
from admbench.scene.contract import NUM_FUTURE

MIN_SCALE = 1e-3
RANKINGS = ("actor", "trajectory")  # what g_prob reads: the actor's features, or them and each mode
TRAJECTORY_UNIT = 10.0  # metres per unit of the trajectories the scorer reads (forecasts span ~0-100 m)


def positive_scale(x: torch.Tensor) -> torch.Tensor:
    """HiVT's scale activation: ELU + 1 + 1e-3 (strictly positive, smooth)."""
    return F.elu(x, alpha=1.0) + 1.0 + MIN_SCALE


class TrajectoryScorer(nn.Module):
    """The paper's g_prob plus a correction read from each mode's own trajectory: logit_k =
    g_prob(feats)_k + MLP(feats ⊕ e_k ⊕ (e_k - mean_j e_j)), e_k = embed(trajectory k, metres, local
    frame). The last term lets a mode be scored against its siblings. The correction's last layer
    starts at zero, so an untrained scorer ranks as g_prob does and departs from it only as far as
    the ranking loss moves it. Trajectories are read, not trained: the ranking loss moves only the
    scorer."""

    def __init__(self, dim: int, num_modes: int, num_future: int = NUM_FUTURE) -> None:
        super().__init__()
        self.actor = mlp([2 * dim, dim, num_modes])
        self.embed = mlp([num_future * 2, dim, dim])
        self.score = mlp([4 * dim, dim, 1])

    def zero_correction(self) -> None:
        last = self.score[-1]
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(self, feats: torch.Tensor, trajectories: torch.Tensor) -> torch.Tensor:
        n, k = trajectories.shape[:2]
        e = self.embed(trajectories.detach().reshape(n, k, -1) / TRAJECTORY_UNIT)
        x = torch.cat([feats[:, None].expand(n, k, feats.shape[-1]), e, e - e.mean(1, keepdim=True)], dim=-1)
        return self.actor(feats) + self.score(x).squeeze(-1)


class ModeHeads(nn.Module):
    """g_proj, g_prob (logits [N, K]) and g_laplace (scale [N, 30, 2], metres)."""

    def __init__(self, dim: int, num_modes: int, num_future: int = NUM_FUTURE, ranking: str = "actor") -> None:
        super().__init__()
        if ranking not in RANKINGS:
            raise ValueError(f"ranking must be one of {', '.join(RANKINGS)}, got {ranking!r}")
        self.num_future, self.ranking = num_future, ranking
        self.proj = nn.Linear(dim, dim)
        self.prob: nn.Module = (mlp([2 * dim, dim, num_modes]) if ranking == "actor"
                                else TrajectoryScorer(dim, num_modes, num_future))
        self.laplace = mlp([2 * dim, dim, num_future * 2])
        self.apply(init_weights)
        if ranking == "trajectory":
            self.prob.zero_correction()

    def features(self, local: torch.Tensor, global_: torch.Tensor) -> torch.Tensor:
        return torch.cat([local, self.proj(global_)], dim=-1)

    def logits(self, feats: torch.Tensor, trajectories: torch.Tensor | None = None) -> torch.Tensor:
        """[N, K] mode logits; ``trajectories`` [N, K, F, 2] (metres) are needed by the trajectory ranking."""
        if self.ranking == "actor":
            return self.prob(feats)
        if trajectories is None:
            raise ValueError("the trajectory ranking scores the modes' trajectories: pass them")
        return self.prob(feats, trajectories)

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
