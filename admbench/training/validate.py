"""Cheap validation during training: AGENT minADE / minFDE / MR at K=6 from ``model.predict``.

The definitions are the official ones (best of K by final displacement, minADE is that
trajectory's ADE, miss when FDE > 2 m strictly); this is the per-epoch signal that picks the
``-best`` checkpoint, not the evaluation that the tables report (``admbench eval`` does that).
Sampling uses a generator seeded the same way every epoch, so epochs are compared on equal noise.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from admbench.data.batch import Batch
from admbench.models.base import ForecastModel, local_to_scene

MISS_THRESHOLD_M = 2.0


def displacement_errors(
    model: ForecastModel,
    batch: Batch,
    k: int,
    actor_index: torch.Tensor,
    sampler: str | None,
    steps: int | None,
    generator: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(ADE, FDE) of the min-FDE forecast of each actor in ``actor_index``, float64 [A] each."""
    forecast = model.predict(batch, k=k, actor_index=actor_index, sampler=sampler, steps=steps, generator=generator)
    pred = local_to_scene(forecast, batch).double()  # [A,K,30,2] scene frame
    idx = forecast.actor_index
    truth = (batch.y[idx] + batch.positions[idx, 19][:, None, :]).double()  # [A,30,2]
    err = torch.linalg.vector_norm(pred - truth[:, None], dim=-1)  # [A,K,30]
    fde = err[..., -1]
    best = torch.argmin(fde, dim=1)
    rows = torch.arange(err.shape[0], device=err.device)
    return err[rows, best].mean(-1), fde[rows, best]


@torch.no_grad()
def validate(
    model: ForecastModel,
    batches: Iterable[Batch],
    device: torch.device,
    *,
    k: int = 6,
    max_scenes: int | None = None,
    sampler: str | None = None,
    steps: int | None = None,
    seed: int = 0,
) -> dict[str, float]:
    """Mean AGENT minADE/minFDE/MR over the first ``max_scenes`` scenes of ``batches``."""
    was_training = model.training
    model.eval()
    generator = torch.Generator(device=device).manual_seed(seed)
    ade_sum = fde_sum = misses = 0.0
    count = 0
    try:
        for batch in batches:
            if batch.y is None:
                continue
            take = batch.num_scenes if max_scenes is None else min(batch.num_scenes, max_scenes - count)
            if take <= 0:
                break
            batch = batch.to(device)
            ade, fde = displacement_errors(model, batch, k, batch.agent_index[:take], sampler, steps, generator)
            ade_sum += float(ade.sum())
            fde_sum += float(fde.sum())
            misses += float((fde > MISS_THRESHOLD_M).sum())
            count += take
            if max_scenes is not None and count >= max_scenes:
                break
    finally:
        model.train(was_training)
    if count == 0:
        return {}
    return {"val_minADE": ade_sum / count, "val_minFDE": fde_sum / count, "val_MR": misses / count, "val_scenes": count}
