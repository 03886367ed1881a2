"""Predictions -> the official Argoverse 1 metrics, per actor and averaged.

Metrics are computed in the **city frame** against the scene's clean raw future: ADE/FDE are
rigid-invariant, so this equals the local-frame numbers for clean inputs, and it stays correct
when noise moves the scene and actor frames. The definitions are :mod:`admbench.metrics.argoverse1`'s
(the only ones in the package).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from admbench.errors import AdmbenchError
from admbench.inference.predict import Predictions
from admbench.metrics.argoverse1 import (
    LEADERBOARD_KS,
    MISS_THRESHOLD,
    PROB_METRIC_NAMES,
    per_scene_dac,
    per_scene_metrics,
)


def leaderboard_ks(k: int) -> tuple[int, ...]:
    """The leaderboard's K=1, 3, 6 that fit under the model's K, and K itself."""
    return tuple(sorted({kk for kk in LEADERBOARD_KS if kk <= k} | {k}))


def score(pred: Predictions, ks: Sequence[int] | None = None, city_maps: Mapping[str, Any] | None = None,
          miss_threshold: float = MISS_THRESHOLD) -> tuple[Any, dict[str, dict[str, float]]]:
    """Per-actor metrics (polars DataFrame, one row per actor with a full future) and their means:
    ``{"K=1": {...}, "K=3": {...}, "K=6": {...}}`` (p-/brier- at every K when the model ranks its
    forecasts; DAC when ``city_maps`` is given)."""
    import polars as pl

    if pred.ground_truth is None:
        raise AdmbenchError("this split has no future to score against (the test split never does)")
    ks = tuple(ks) if ks is not None else leaderboard_ks(pred.trajectories.shape[1])
    keep = pred.has_ground_truth
    if not keep.any():
        raise AdmbenchError("no forecast actor has a complete 30-step future to score against")
    f, gt = pred.trajectories[keep], pred.ground_truth[keep]
    p = None if pred.probabilities is None else pred.probabilities[keep]
    cities = [c for c, k in zip(pred.city, keep) if k]
    cols: dict[str, Any] = {
        "seq_id": pred.seq_id[keep],
        "city": cities,
        "track_id": [t for t, k in zip(pred.track_id, keep) if k],
        "actor": pred.actor[keep],
        "is_focal": pred.is_focal[keep],
    }
    summary: dict[str, dict[str, float]] = {}
    for k in ks:
        per = per_scene_metrics(f, gt, p, k=k, miss_threshold=miss_threshold)
        names = ["minADE", "minFDE", "MR", *(PROB_METRIC_NAMES if p is not None else ())]
        if city_maps is not None:
            per["DAC"] = per_scene_dac(f, cities, city_maps, k=k, probabilities=p)
            names.append("DAC")
        for name in names:
            cols[f"{name}_K{k}"] = per[name]
        cols[f"best_index_K{k}"] = per["best_index"]
        summary[f"K={k}"] = {name: float(per[name].mean()) for name in names}
    return pl.DataFrame(cols), summary
