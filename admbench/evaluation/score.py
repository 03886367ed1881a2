"""Predictions -> the official metrics of their dataset (Argoverse 1 or 2), per actor and averaged.

Metrics are computed in the **city frame** against the scene's clean raw future: ADE/FDE are
rigid-invariant, so this equals the local-frame numbers for clean inputs, and it stays correct
when noise moves the scene and actor frames. The definitions are :mod:`admbench.metrics.argoverse1`'s
for Argoverse 1 scenes and :mod:`admbench.metrics.argoverse2`'s for Argoverse 2 scenes (the only
ones in the package), picked by :mod:`admbench.metrics.by_dataset`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from admbench.errors import AdmbenchError
from admbench.inference.predict import Predictions
from admbench.metrics import by_dataset
from admbench.metrics.argoverse1 import MISS_THRESHOLD, per_scene_dac
from admbench.scene.spec import ARGOVERSE1, dataset_spec


def leaderboard_ks(k: int, dataset: str = ARGOVERSE1.name) -> tuple[int, ...]:
    """The dataset's leaderboard K (AV1: 1, 3, 6; AV2: 1, 6) that fit under the model's K, and K itself."""
    return by_dataset.leaderboard_ks(dataset, k)


def score(pred: Predictions, ks: Sequence[int] | None = None, city_maps: Mapping[str, Any] | None = None,
          miss_threshold: float = MISS_THRESHOLD) -> tuple[Any, dict[str, dict[str, float]]]:
    """Per-actor metrics (polars DataFrame, one row per actor with a full future) and their means:
    ``{"K=1": {...}, "K=3": {...}, "K=6": {...}}`` (p-/brier- at every K when the model ranks its
    forecasts; DAC when ``city_maps`` is given). Argoverse 2 predictions get AV2's metrics at K=1 and 6
    (minADE, minADE@FDE, minFDE, MR, brier-minFDE, brier-minADE; no DAC)."""
    import polars as pl

    spec = dataset_spec(pred.dataset)
    if city_maps is not None and spec.name != ARGOVERSE1.name:
        raise AdmbenchError(f"--maps (drivable area compliance) applies to Argoverse 1 only; {spec.name} scenes "
                            "carry their own maps")
    if pred.ground_truth is None:
        raise AdmbenchError("this split has no future to score against (the test split never does)")
    ks = tuple(ks) if ks is not None else leaderboard_ks(pred.trajectories.shape[1], spec.name)
    keep = pred.has_ground_truth
    if not keep.any():
        raise AdmbenchError(f"no forecast actor has a complete {spec.num_future}-step future to score against")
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
    if pred.scenario_id is not None:  # Argoverse 2: the scenario UUID beside the seq id derived from it
        cols["scenario_id"] = [sid for sid, k in zip(pred.scenario_id, keep) if k]
    summary: dict[str, dict[str, float]] = {}
    for k in ks:
        per = by_dataset.per_actor_metrics(spec.name, f, gt, p, k=k, miss_threshold=miss_threshold)
        names = list(by_dataset.metric_names(spec.name, p is not None))
        if city_maps is not None:
            per["DAC"] = per_scene_dac(f, cities, city_maps, k=k, probabilities=p)
            names.append("DAC")
        for name in names:
            cols[f"{name}_K{k}"] = per[name]
        cols[f"best_index_K{k}"] = per["best_index"]
        summary[f"K={k}"] = {name: float(per[name].mean()) for name in names}
    return pl.DataFrame(cols), summary
