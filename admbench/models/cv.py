"""Constant velocity: no parameters, the floor every learned model must beat.

The velocity is the last observed step displacement with both ends valid (``x[i, t]`` is 0 when
either end is padded, so the latest t with valid t and t-1 is used), rotated into the actor's
local frame and extrapolated over the F future steps (``num_future``: 30 on AV1, 60 on AV2); K identical copies, probabilities uniform. Actors
with no such pair get zero velocity.
"""

from __future__ import annotations

import torch
from torch import nn

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.models.base import Forecast, ForecastModel
from admbench.models.config import CVConfig
from admbench.models.encoder import rotate


def constant_velocity(batch: Batch, actor_index: torch.Tensor, num_future: int) -> torch.Tensor:
    """[A, F, 2] local-frame constant-velocity futures over ``num_future`` = F steps."""
    hist = batch.num_history
    valid = ~batch.padding_mask[actor_index, :hist]
    pair = valid[:, 1:] & valid[:, :-1]  # [A, H - 1], displacement into step t+1 is valid
    steps = torch.arange(1, hist, device=pair.device)
    last = torch.where(pair, steps, torch.zeros_like(steps)).max(dim=1).values  # 0 = none
    vel = batch.x[actor_index, last] * (last > 0)[:, None].to(batch.x.dtype)
    a = batch.rotate_angles[actor_index]
    vel = rotate(vel, torch.cos(a), torch.sin(a))
    mult = torch.arange(1, num_future + 1, device=vel.device, dtype=vel.dtype)
    return vel[:, None, :] * mult[None, :, None]


class ConstantVelocity(ForecastModel):
    def __init__(self, config: CVConfig, name: str = "cv") -> None:
        super().__init__()
        self.name, self.config, self.stages = name, config, ()

    def configure_stage(self, stage: int) -> list[nn.Parameter]:
        raise AdmbenchError(f"model {self.name} has no parameters and no training stages")

    def losses(self, batch: Batch, stage: int) -> dict[str, torch.Tensor]:
        raise AdmbenchError(f"model {self.name} has no parameters and no training stages")

    @torch.inference_mode()
    def predict(self, batch: Batch, k: int = 6, actor_index: torch.Tensor | None = None, sampler: str | None = None,
                steps: int | None = None, generator: torch.Generator | None = None) -> Forecast:
        """K identical constant-velocity trajectories, probabilities 1/K."""
        c = self.config
        if (batch.num_history, batch.num_future) != (c.num_history, c.num_future):
            raise AdmbenchError(f"model {self.name} is configured for {c.num_history} observed / {c.num_future} "
                                f"future steps, the batch has {batch.num_history} / {batch.num_future}")
        idx = batch.agent_index if actor_index is None else actor_index.to(batch.agent_index.device)
        traj = constant_velocity(batch, idx, c.num_future)[:, None].expand(-1, k, -1, -1).contiguous()
        probs = torch.full((idx.shape[0], k), 1.0 / k, device=traj.device)
        return Forecast(actor_index=idx, trajectories=traj, probabilities=probs)
