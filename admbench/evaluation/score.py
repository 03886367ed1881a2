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

import numpy as np

from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError
from admbench.inference.predict import Predictions
from admbench.metrics import by_dataset
from admbench.metrics.argoverse1 import MISS_THRESHOLD, per_scene_dac
from admbench.scene.spec import ARGOVERSE1, dataset_spec


def spec_is_av2(dataset: str) -> bool:
    """Whether ``dataset`` is scored by Argoverse 2's definitions (gaps masked, no DAC)."""
    return by_dataset.masks_gaps(dataset)


def leaderboard_ks(k: int, dataset: str = ARGOVERSE1.name) -> tuple[int, ...]:
    """The dataset's leaderboard K (AV1: 1, 3, 6; AV2: 1, 6) that fit under the model's K, and K itself."""
    return by_dataset.leaderboard_ks(dataset, k)


def scored_actors(pred: Predictions) -> tuple[np.ndarray, np.ndarray | None]:
    """(which actors are scored [A], their future-step mask [A', F] or None when every step counts).

    Argoverse 1 scores actors with the whole 30-step future (argoverse-api's rule). Argoverse 2 scores
    every forecast actor with at least one target step, gaps masked by QCNet's rule
    (:mod:`admbench.metrics.argoverse2`); an actor without one -- its track misses every future step,
    or the last observed step, which masks the whole future as HiVT and QCNet do -- is left out and
    counted (``left_out``)."""
    if spec_is_av2(pred.dataset) and pred.ground_truth_valid is not None:
        keep = pred.ground_truth_valid.any(axis=1)
        return keep, pred.ground_truth_valid[keep]
    return pred.has_ground_truth, None


def left_out(pred: Predictions) -> int:
    """How many forecast actors :func:`scored_actors` leaves out (0 for a split without futures)."""
    if pred.ground_truth is None:
        return 0
    return int((~scored_actors(pred)[0]).sum())


# The ground truth of real scenes lies on the drivable area (Argoverse 1 val mini: 99-100 % of the AGENTs'
# points, 78-83 % of all actors'; docs/reliability.md); a map
# of another place leaves almost none of it there. Below this share the map is refused, not scored.
MIN_TRUTH_ON_MAP = 0.5
EXTENT_MARGIN = 100.0  # m beyond the outermost lane centerline that a scene's positions may lie


def check_map_covers(seq_ids: np.ndarray, cities: Sequence[str], truth: np.ndarray, city_maps: Mapping[str, Any]
                     ) -> None:
    """Refuse a map that does not cover the scenes it would score (DAC against another city's map
    is a number, not a result): each scene's ground truth must lie within the map's extent, and at
    least :data:`MIN_TRUTH_ON_MAP` of each city's ground-truth points on its drivable area."""
    city_arr = np.asarray(cities)
    where = getattr(city_maps, "root", None)
    for city in np.unique(city_arr):
        try:
            city_map = city_maps[str(city)]
        except KeyError:
            raise AdmbenchError(f"the map has no city {str(city)!r}, which the scenes are in", where) from None
        sel = city_arr == city
        pts = truth[sel]  # [n, F, 2]
        extent = getattr(city_map, "extent", None)
        if extent is not None:
            xmin, ymin, xmax, ymax = extent
            inside = ((pts[..., 0] >= xmin - EXTENT_MARGIN) & (pts[..., 0] <= xmax + EXTENT_MARGIN)
                      & (pts[..., 1] >= ymin - EXTENT_MARGIN) & (pts[..., 1] <= ymax + EXTENT_MARGIN)).any(axis=1)
            if not inside.all():
                bad = int(np.asarray(seq_ids)[sel][~inside][0])
                raise AdmbenchError(f"scene {bad} ({city}) lies outside the map of {city} (its lanes span x "
                                    f"{xmin:.0f}..{xmax:.0f}, y {ymin:.0f}..{ymax:.0f}): the map does not "
                                    "cover these scenes", where)
        share = float(np.mean(city_map.on_drivable_area(pts)))
        if share < MIN_TRUTH_ON_MAP:
            raise AdmbenchError(f"only {share:.0%} of the ground-truth positions of the {city} scenes lie on this "
                                f"map's drivable area (at least {MIN_TRUTH_ON_MAP:.0%} expected): the map does not "
                                "match the scenes", where)


def score(pred: Predictions, ks: Sequence[int] | None = None, city_maps: Mapping[str, Any] | None = None,
          miss_threshold: float = MISS_THRESHOLD, check_cover: bool = False
          ) -> tuple[Any, dict[str, dict[str, float]]]:
    """Per-actor metrics (polars DataFrame, one row per scored actor, :func:`scored_actors`) and their means:
    ``{"K=1": {...}, "K=3": {...}, "K=6": {...}}`` (p-/brier- at every K when the model ranks its
    forecasts; DAC when ``city_maps`` is given). Argoverse 2 predictions get AV2's metrics at K=1 and 6
    (minADE, minADE@FDE, minFDE, MR, brier-minFDE, brier-minADE; no DAC). ``check_cover``: refuse maps
    that do not cover the scenes (:func:`check_map_covers`; what ``eval --maps`` does)."""
    import polars as pl

    spec = dataset_spec(pred.dataset)
    if city_maps is not None and not get_dataset(spec.name).drivable_area:
        raise AdmbenchError(f"--maps (drivable area compliance) applies to Argoverse 1 only; {spec.name} scenes "
                            "carry their own maps")
    if pred.ground_truth is None:
        raise AdmbenchError("this split has no future to score against (the test split never does)")
    ks = tuple(ks) if ks is not None else leaderboard_ks(pred.trajectories.shape[1], spec.name)
    keep, valid = scored_actors(pred)
    if not keep.any():
        need = "a valid future step" if valid is not None else f"a complete {spec.num_future}-step future"
        raise AdmbenchError(f"no forecast actor has {need} to score against")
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
    if city_maps is not None and check_cover:
        check_map_covers(pred.seq_id[keep], cities, gt, city_maps)
    summary: dict[str, dict[str, float]] = {}
    for k in ks:
        per = by_dataset.per_actor_metrics(spec.name, f, gt, p, k=k, miss_threshold=miss_threshold, valid=valid)
        names = list(by_dataset.metric_names(spec.name, p is not None))
        if city_maps is not None:
            per["DAC"] = per_scene_dac(f, cities, city_maps, k=k, probabilities=p)
            names.append("DAC")
        for name in names:
            cols[f"{name}_K{k}"] = per[name]
        cols[f"best_index_K{k}"] = per["best_index"]
        summary[f"K={k}"] = {name: float(per[name].mean()) for name in names}
    return pl.DataFrame(cols), summary
