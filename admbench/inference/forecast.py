"""One batch through a model: the single place ``model.predict`` is called outside the zoo.

Every consumer (evaluation, the tables, the renderer, the submission writer, training validation
and the benchmarks) goes through :func:`forecast_batch`, so the sampler options, the frame algebra
(:func:`~admbench.models.base.local_to_scene`, :func:`~admbench.models.base.scene_to_city`) and the
ordering of modes (descending probability, stable) are decided once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from admbench.core.memory import retain_freed_memory
from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.inference.options import SamplerOptions
from admbench.models.base import Forecast, ForecastModel, local_to_scene, scene_to_city

FRAMES = ("scene", "city")


@dataclass
class BatchForecast:
    """K forecasts per selected actor in one frame, by descending probability (stable)."""

    actor_index: torch.Tensor  # int64 [A], batch-global
    trajectories: np.ndarray  # float64 [A, K, F, 2], scene or city frame
    probabilities: np.ndarray | None  # float64 [A, K] as the model gave them (None: no ranking)


def select_actors(batch: Batch, agents: str) -> torch.Tensor:
    """Batch-global actor indices to forecast: each scene's AGENT, or every actor present at the last
    observed step with the whole future (the actors the training loss and ``--agents all`` score)."""
    if agents == "focal":
        return batch.agent_index
    return torch.nonzero(~batch.padding_mask[:, batch.num_history - 1:].any(dim=1)).flatten()


def sample(model: ForecastModel, batch: Batch, actor_index: torch.Tensor | None, sampling: SamplerOptions,
           generator: torch.Generator | None) -> Forecast:
    """``model.predict`` with the sampler options (local frames, the model's own mode order); the
    process keeps freed memory for the next call (:func:`~admbench.core.memory.retain_freed_memory`)."""
    retain_freed_memory()
    return model.predict(batch, k=sampling.k, actor_index=actor_index, sampler=sampling.sampler,
                         steps=sampling.steps, generator=generator)


def forecast_batch(model: ForecastModel, batch: Batch, actor_index: torch.Tensor | None, sampling: SamplerOptions,
                   generator: torch.Generator | None, frame: str = "city") -> BatchForecast:
    """Forecasts for ``actor_index`` (None: every AGENT) of a batch already on the model's device,
    brought to ``frame`` (float64) and sorted by descending probability."""
    if frame not in FRAMES:
        raise AdmbenchError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
    fc = sample(model, batch, actor_index, sampling, generator)
    scene = local_to_scene(fc, batch)
    traj = (scene_to_city(scene, batch, fc.actor_index) if frame == "city" else scene.detach().double()).cpu().numpy()
    probs = None if fc.probabilities is None else fc.probabilities.detach().double().cpu().numpy()
    if probs is not None:
        order = np.argsort(-probs, axis=1, kind="stable")
        traj = np.take_along_axis(traj, order[:, :, None, None], axis=1)
        probs = np.take_along_axis(probs, order, axis=1)
    return BatchForecast(fc.actor_index, traj, probs)


def scene_frame_truth(batch: Batch, actor_index: torch.Tensor) -> np.ndarray:
    """float64 [A, F, 2]: the actors' futures in the scene frame (offsets from the last observed step)."""
    if batch.y is None:
        raise AdmbenchError("this batch has no future (test split)")
    idx = actor_index
    return (batch.y[idx] + batch.positions[idx, batch.num_history - 1][:, None, :]).double().cpu().numpy()


def sync(device: torch.device) -> None:
    """Wait for the device's queued work (so wall-clock timings measure it)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
