"""Cheap validation during training: AGENT minADE / minFDE / MR at K from the inference path.

The forecasts come from :func:`admbench.inference.forecast_batch` (the call evaluation makes) and
the numbers from the official definitions of the batch's dataset
(:func:`admbench.metrics.by_dataset.per_actor_metrics`: on Argoverse 1 best of K by final
displacement, minADE is that trajectory's ADE; on Argoverse 2 minADE is the smallest ADE of the K;
miss when FDE > 2 m strictly), in the scene frame, where the batch's futures already are. This is the
per-epoch signal that picks the ``-best`` checkpoint, not the evaluation that the tables report
(``admbench eval`` does that). Sampling uses a generator seeded the same way every epoch, so
epochs are compared on equal noise.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch

from admbench.data.batch import Batch
from admbench.inference.forecast import forecast_batch, scene_frame_truth
from admbench.inference.options import SamplerOptions
from admbench.metrics.by_dataset import per_actor_metrics
from admbench.models.base import ForecastModel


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
    sampling = SamplerOptions(k=k, sampler=sampler, steps=steps)
    per: dict[str, list[np.ndarray]] = {"minADE": [], "minFDE": [], "MR": []}
    count = 0
    try:
        for batch in batches:
            if batch.y is None:
                continue
            take = batch.num_scenes if max_scenes is None else min(batch.num_scenes, max_scenes - count)
            if take <= 0:
                break
            batch = batch.to(device)
            fc = forecast_batch(model, batch, batch.agent_index[:take], sampling, generator, frame="scene")
            # the model's K modes, unranked: the official definitions without probabilities
            # the target steps (a focal track with gaps scores on its valid steps, one without any is
            # left out: admbench.evaluation.score.scored_actors)
            target = (~batch.padding_mask[fc.actor_index, batch.num_history:]).cpu().numpy()
            keep = target.any(axis=1)
            count += take
            if not keep.any():
                continue
            metrics = per_actor_metrics(batch.dataset, fc.trajectories[keep],
                                        scene_frame_truth(batch, fc.actor_index)[keep], None, k=k,
                                        valid=None if target[keep].all() else target[keep])
            for name, values in per.items():
                values.append(metrics[name])
            if max_scenes is not None and count >= max_scenes:
                break
    finally:
        model.train(was_training)
    if count == 0 or not per["minFDE"]:
        return {}
    means = {name: float(np.concatenate(values).mean()) for name, values in per.items()}
    return {"val_minADE": means["minADE"], "val_minFDE": means["minFDE"], "val_MR": means["MR"], "val_scenes": count}
