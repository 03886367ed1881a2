"""Loss terms shared by the diffusion models and the HiVT baseline (HiVT's definitions).

- best mode = argmin over K of the *summed* per-step L2 over valid future steps (not FDE);
- Laplace NLL log(2b) + |y - mu| / b of the best mode, averaged over valid (actor, step, coord)
  elements, b clamped at 1e-6;
- soft-target cross-entropy with targets softmax_K(-l2 / valid_steps) (detached), averaged over
  actors with at least one valid future step.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def summed_l2(trajectories: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """[A, K] sum over valid steps of ||traj - target|| for trajectories [A, K, 30, 2], target [A, 30, 2]."""
    err = torch.linalg.vector_norm(trajectories - target[:, None], dim=-1)  # [A, K, 30]
    return (err * mask[:, None].to(err.dtype)).sum(-1)


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values[mask]``; 0 (still attached to the graph) when the mask is empty."""
    return values[mask].mean() if bool(mask.any()) else values.sum() * 0.0


def laplace_nll(loc: torch.Tensor, scale: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean Laplace NLL over the valid elements; loc/scale/target [A, 30, 2], mask [A, 30]."""
    b = scale.clamp_min(1e-6)
    nll = torch.log(2 * b) + (target - loc).abs() / b
    return masked_mean(nll, mask[..., None].expand_as(nll))


def best_of_k(trajectories: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
              l2: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(best trajectory [A, 30, 2], l2 [A, K]) by summed L2."""
    if l2 is None:
        l2 = summed_l2(trajectories, target, mask)
    best = l2.argmin(dim=1)
    return trajectories[torch.arange(trajectories.shape[0], device=best.device), best], l2


def soft_target_ce(logits: torch.Tensor, l2: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """HiVT's soft-target CE: targets softmax(-l2 / valid_steps) over K, detached."""
    steps = mask.sum(-1)
    keep = steps > 0
    if not bool(keep.any()):
        return logits.sum() * 0.0
    target = F.softmax(-l2[keep] / steps[keep, None].to(l2.dtype), dim=-1).detach()
    return -(target * F.log_softmax(logits[keep], dim=-1)).sum(-1).mean()


def other_modes_nll(trajectories: torch.Tensor, l2: torch.Tensor, scale: torch.Tensor, target: torch.Tensor,
                    mask: torch.Tensor) -> torch.Tensor:
    """Laplace NLL of every mode but the best (by ``l2`` [A, K]) of ``trajectories`` [A, K, F, 2]: the
    share of relaxed winner-takes-all (Rupprecht et al. 2017) that pulls the losing modes towards the
    future, so that no mode is left where no future ever goes."""
    a, k = l2.shape
    if k < 2:
        return trajectories.sum() * 0.0
    lose = torch.ones_like(l2, dtype=torch.bool)
    lose[torch.arange(a, device=l2.device), l2.argmin(dim=1)] = False
    f = trajectories.shape[2]
    loc = trajectories[lose]  # [A*(K-1), F, 2]
    rep = lambda x: x[:, None].expand(a, k, *x.shape[1:])[lose]  # noqa: E731 - the same row for each mode
    return laplace_nll(loc.view(-1, f, 2), rep(scale), rep(target), rep(mask))
