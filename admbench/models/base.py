"""What every model in the zoo promises: losses for training, forecasts for evaluation.

Frames: a forecast for actor i is in that actor's *local* frame, as HiVT predicts it: offsets from
the actor's scene-frame position at step 19, rotated by its ``rotate_angles[i]`` (HiVT's
``y_i @ R_i``).  :func:`local_to_scene` and :func:`scene_to_city` undo the two rotations (the
author's recipe in HiVT's GitHub issues/14), so metrics, renderers and the submission writer never
reimplement frame algebra.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from admbench.data.batch import Batch


@dataclass
class Forecast:
    """K trajectories per selected actor, in each actor's local frame."""

    actor_index: torch.Tensor  # int64 [A], batch-global actors these forecasts are for
    trajectories: torch.Tensor  # float32 [A, K, F, 2]
    probabilities: torch.Tensor | None  # float32 [A, K], sums to 1 (None: no ranking, use order)


def rotation_matrices(angles: torch.Tensor) -> torch.Tensor:
    """[..., 2, 2] matrices [[cos, -sin], [sin, cos]] (HiVT's rotate_mat)."""
    c, s = torch.cos(angles), torch.sin(angles)
    return torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)


def local_to_scene(forecast: Forecast, batch: Batch) -> torch.Tensor:
    """[A, K, F, 2] forecast in the scene frame: pred @ R_iᵀ + positions[i, now] (now = H - 1)."""
    idx = forecast.actor_index
    rot = rotation_matrices(batch.rotate_angles[idx].to(forecast.trajectories.dtype))  # [A,2,2]
    origin = batch.positions[idx, batch.num_history - 1].to(forecast.trajectories.dtype)  # [A,2]
    return torch.einsum("akti,aji->aktj", forecast.trajectories, rot) + origin[:, None, None, :]


def scene_to_city(points: torch.Tensor, batch: Batch, actor_index: torch.Tensor) -> torch.Tensor:
    """[A, ...,2] scene-frame points of the given actors -> city frame (float64): q @ R(θ)ᵀ + origin."""
    scene = batch.actor_scene[actor_index]
    rot = rotation_matrices(batch.theta[scene])  # float64 [A,2,2]
    flat = points.to(torch.float64).reshape(points.shape[0], -1, 2)
    city = torch.einsum("api,aji->apj", flat, rot) + batch.origin[scene][:, None, :]
    return city.reshape(points.shape).to(torch.float64)


class ForecastModel(nn.Module):
    """Base class of the zoo. Subclasses set ``name`` and ``config`` (a dataclass) and implement
    :meth:`losses` and :meth:`predict`; training code never looks inside a model."""

    name: str = "base"
    config: Any
    stages: tuple[int, ...] = (1,)  # the training stages this model has

    def configure_stage(self, stage: int) -> list[nn.Parameter]:
        """Freeze/unfreeze for ``stage``; return the parameters the optimiser should train."""
        raise NotImplementedError

    def losses(self, batch: Batch, stage: int) -> dict[str, torch.Tensor]:
        """Scalar loss terms for ``stage``; key ``"loss"`` is the total to back-propagate."""
        raise NotImplementedError

    def from_earlier_stage(self, state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The weights of an earlier stage's checkpoint as this model loads them. A model whose next
        stage may rebuild a head the earlier stage did not train (a ``[model]`` override of stage 2)
        takes that head's fresh weights here; by default the state is loaded as it is."""
        return state

    @torch.no_grad()
    def predict(
        self,
        batch: Batch,
        k: int = 6,
        actor_index: torch.Tensor | None = None,
        sampler: str | None = None,
        steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> Forecast:
        """K forecasts for ``actor_index`` (default: every scene's AGENT, ``batch.agent_index``).

        ``sampler``/``steps`` pick the diffusion sampler (``adm``, ``ddpm``, ``ddim``) for the
        diffusion models and are ignored elsewhere; ``generator`` makes sampling reproducible."""
        raise NotImplementedError
