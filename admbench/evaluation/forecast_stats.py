"""What the official metrics do not show about a set of K forecasts: how far apart they end, and
how jagged they are, with the ground truth's jaggedness beside it.

- ``diversity_m``: the mean pairwise distance between the K final points of an actor's forecasts,
  averaged over actors (metres; 0 when all K coincide, as constant velocity's do);
- ``smooth_m``: the mean norm of the second difference ``p[t+1] - 2 p[t] + p[t-1]`` over every step
  of every forecast (metres per step squared): a straight or constant-acceleration path scores its
  acceleration, a zig-zag of amplitude a about 4a;
- ``smooth_gt_m``: the same of the ground-truth futures of the scored actors, the value a forecast
  as smooth as real driving would reach.

Every figure is rigid-invariant, so the city frame the predictions are in gives the local numbers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from admbench.inference.predict import Predictions


def smoothness(trajectories: np.ndarray) -> float:
    """Mean norm of the second difference of trajectories [..., T, 2] (see the module docstring)."""
    t = np.asarray(trajectories, dtype=np.float64)
    if t.shape[-2] < 3 or t.size == 0:
        return float("nan")
    d2 = t[..., 2:, :] - 2 * t[..., 1:-1, :] + t[..., :-2, :]
    return float(np.linalg.norm(d2, axis=-1).mean())


def diversity(trajectories: np.ndarray) -> float:
    """Mean over actors of the mean distance between the final points of each pair of its K forecasts
    ([A, K, T, 2]); 0 for K = 1."""
    t = np.asarray(trajectories, dtype=np.float64)
    a, k = t.shape[0], t.shape[1]
    if a == 0:
        return float("nan")
    if k < 2:
        return 0.0
    end = t[:, :, -1]  # [A, K, 2]
    dist = np.linalg.norm(end[:, :, None] - end[:, None], axis=-1)  # [A, K, K]
    i, j = np.triu_indices(k, 1)
    return float(dist[:, i, j].mean())


def forecast_stats(pred: Predictions) -> dict[str, float | None]:
    """``diversity_m`` and ``smooth_m`` of all predicted forecasts, ``smooth_gt_m`` of the scored
    actors' ground truth (None without one)."""
    gt = None
    if pred.ground_truth is not None and bool(np.any(pred.has_ground_truth)):
        gt = smoothness(pred.ground_truth[pred.has_ground_truth])
    return {"diversity_m": diversity(pred.trajectories), "smooth_m": smoothness(pred.trajectories),
            "smooth_gt_m": gt}
