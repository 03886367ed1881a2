"""Argoverse 1 forecasting metrics, exactly as the official evaluation defines them.

The definitions are those of argoverse-api ``evaluation/eval_forecasting.py``
(``get_displacement_errors_and_miss_rate`` and ``get_drivable_area_compliance``), which also scored
the leaderboard (``../shared/reference/argoverse1.md`` section 5). Per scene:

1. with probabilities, stable-sort the M forecasts by descending probability, keep the top
   ``min(K, M)`` and renormalise their probabilities to sum to 1; without, keep the first ``min(K, M)``;
2. the best forecast is the one with the smallest FDE (ties go to the first, in the pruned order);
3. minADE is the ADE *of that min-FDE forecast* (not the smallest ADE);
4. a miss is ``FDE > miss_threshold`` (strict);
5. with p the best forecast's renormalised probability: p-minADE/p-minFDE add
   ``min(-ln p, -ln 0.05)``, p-MR is 1 for a miss and ``1 - p`` otherwise, brier-minADE/-minFDE add
   ``(1 - p)²``;
6. every value is the mean over scenes.

Everything here is vectorised over scenes ([S, M, H, 2] arrays, no per-scene Python loop) and
computed in float64, so it agrees with the official per-scene loop to floating-point precision
(tests/test_metrics.py checks it against an independent loop that mirrors the official code).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

from admbench.errors import AdmbenchError
from admbench.scene.contract import NUM_FUTURE

LOW_PROB_THRESHOLD = 0.05  # the official LOW_PROB_THRESHOLD_FOR_METRICS: -ln p is capped at -ln 0.05
MISS_THRESHOLD = 2.0  # leaderboard setting (the official unit tests use 1.0)
HORIZON = NUM_FUTURE  # the official horizon: 30 steps, 3 s
MAX_GUESSES = 6
LEADERBOARD_KS = (1, 3, 6)  # the server reported minADE/minFDE/MR/DAC at these K

METRIC_NAMES = ("minADE", "minFDE", "MR")
PROB_METRIC_NAMES = ("p-minADE", "p-minFDE", "p-MR", "brier-minADE", "brier-minFDE")


class DrivableAreaMap(Protocol):
    """What DAC needs from one city's map (admbench.maps.hdmap's city map provides it)."""

    def on_drivable_area(self, xy: np.ndarray) -> np.ndarray:  # [P, 2] city frame -> bool [P]
        ...


def _check(forecasts: np.ndarray, ground_truth: np.ndarray | None, probabilities: np.ndarray | None,
           k: int, horizon: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    f = np.asarray(forecasts, dtype=np.float64)
    if f.ndim != 4 or f.shape[-1] != 2 or f.shape[1] < 1:
        raise AdmbenchError(f"forecasts must be [S, M>=1, H, 2], got shape {list(f.shape)}")
    if k < 1:
        raise AdmbenchError(f"k must be >= 1, got {k}")
    if horizon < 1:
        raise AdmbenchError(f"horizon must be >= 1, got {horizon}")
    gt = None
    if ground_truth is not None:
        gt = np.asarray(ground_truth, dtype=np.float64)
        if gt.ndim != 3 or gt.shape[0] != f.shape[0] or gt.shape[-1] != 2:
            raise AdmbenchError(f"ground truth must be [S={f.shape[0]}, H, 2], got shape {list(gt.shape)}")
        if min(gt.shape[1], horizon) != min(f.shape[2], horizon):
            raise AdmbenchError(
                f"forecasts have {f.shape[2]} steps and ground truth {gt.shape[1]}: "
                f"both need at least horizon={horizon} (or the same length)"
            )
    p = None
    if probabilities is not None:
        p = np.asarray(probabilities, dtype=np.float64)
        if p.shape != f.shape[:2]:
            raise AdmbenchError(f"probabilities must be [S, M] = {list(f.shape[:2])}, got {list(p.shape)}")
    return f, gt, p


def prune(forecasts: np.ndarray, probabilities: np.ndarray | None, k: int
          ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """The official top-K selection: ``(forecasts [S,K',H,2], renormalised probs [S,K'] | None,
    original indices [S,K'])`` with K' = min(K, M). By probability (stable, descending) when given,
    else the first K'."""
    s, m = forecasts.shape[:2]
    kk = min(k, m)
    if probabilities is None:
        order = np.broadcast_to(np.arange(kk), (s, kk))
        return forecasts[:, :kk], None, order
    # stable argsort of the negated probabilities, as the official code sorts [-x for x in probs]
    order = np.argsort(-probabilities, axis=1, kind="stable")[:, :kk]
    kept = np.take_along_axis(forecasts, order[:, :, None, None], axis=1)
    p = np.take_along_axis(probabilities, order, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = p / p.sum(axis=1, keepdims=True)
    return kept, p, order


def point_distances(forecasts: np.ndarray, ground_truth: np.ndarray) -> np.ndarray:
    """Euclidean error of every forecast point [S, K, H] from forecasts [S, K, H, 2] and ground truth
    [S, H, 2] (sqrt of dx^2 + dy^2, the official codes' formula; both benchmarks use it)."""
    diff = forecasts - ground_truth[:, None]
    return np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)


def per_scene_metrics(
    forecasts: np.ndarray,
    ground_truth: np.ndarray,
    probabilities: np.ndarray | None = None,
    k: int = MAX_GUESSES,
    horizon: int = HORIZON,
    miss_threshold: float = MISS_THRESHOLD,
) -> dict[str, np.ndarray]:
    """Per-scene values whose means are :func:`forecasting_metrics`.

    Keys (each [S]): ``minADE``, ``minFDE`` (float64), ``MR`` (float64 0/1), ``best_index`` (int64,
    index of the min-FDE forecast in the *input* order), and with probabilities ``best_probability``
    (renormalised) and the ``p-``/``brier-`` values."""
    f, gt, p = _check(forecasts, ground_truth, probabilities, k, horizon)
    kept, pk, order = prune(f, p, k)
    dist = point_distances(kept[:, :, :horizon], gt[:, :horizon])  # [S, K', H]
    fde_all = dist[:, :, -1]
    best = np.argmin(fde_all, axis=1)  # first minimum, as the official strict "<" scan
    rows = np.arange(f.shape[0])
    fde = fde_all[rows, best]
    ade = dist[rows, best].mean(axis=1)
    miss = fde > miss_threshold
    out: dict[str, np.ndarray] = {
        "minADE": ade,
        "minFDE": fde,
        "MR": miss.astype(np.float64),
        "best_index": np.asarray(order[rows, best], dtype=np.int64),
    }
    if pk is not None:
        pb = pk[rows, best]
        with np.errstate(divide="ignore"):
            penalty = np.minimum(-np.log(pb), -np.log(LOW_PROB_THRESHOLD))
        brier = (1.0 - pb) ** 2
        out.update({
            "best_probability": pb,
            "p-minADE": penalty + ade,
            "p-minFDE": penalty + fde,
            "p-MR": np.where(miss, 1.0, 1.0 - pb),
            "brier-minADE": brier + ade,
            "brier-minFDE": brier + fde,
        })
    return out


def forecasting_metrics(
    forecasts: np.ndarray,
    ground_truth: np.ndarray,
    probabilities: np.ndarray | None = None,
    k: int = MAX_GUESSES,
    horizon: int = HORIZON,
    miss_threshold: float = MISS_THRESHOLD,
) -> dict[str, float]:
    """The official ``get_displacement_errors_and_miss_rate`` over S scenes.

    ``forecasts`` [S, M, H, 2], ``ground_truth`` [S, H, 2], ``probabilities`` [S, M] or None. Returns
    minADE, minFDE, MR and, with probabilities, p-minADE, p-minFDE, p-MR, brier-minADE, brier-minFDE.
    Any rigid frame gives the same values, so local, scene and city frames are all correct inputs."""
    per = per_scene_metrics(forecasts, ground_truth, probabilities, k, horizon, miss_threshold)
    if per["minADE"].size == 0:
        raise AdmbenchError("no scenes to evaluate")
    names = METRIC_NAMES + (PROB_METRIC_NAMES if probabilities is not None else ())
    return {name: float(per[name].mean()) for name in names}


def per_scene_dac(
    forecasts_city: np.ndarray,
    cities: Sequence[str],
    city_maps: Mapping[str, DrivableAreaMap],
    k: int = MAX_GUESSES,
    probabilities: np.ndarray | None = None,
) -> np.ndarray:
    """Per-scene drivable-area compliance [S]: the share of the first ``min(K, M)`` forecasts whose
    every point lies on the drivable area (official ``get_drivable_area_compliance``).

    The official function takes the first K in the order given; pass ``probabilities`` to take the
    top K by probability instead (what the server did for a file with probabilities), which is the
    same as ordering the forecasts by descending probability first."""
    f, _, p = _check(forecasts_city, None, probabilities, k, HORIZON)
    if len(cities) != f.shape[0]:
        raise AdmbenchError(f"{len(cities)} city names for {f.shape[0]} scenes")
    kept, _, _ = prune(f, p, k)
    s, kk, h, _ = kept.shape
    on = np.zeros((s, kk, h), dtype=bool)
    city_arr = np.asarray(cities)
    for city in np.unique(city_arr):  # one raster lookup per city, all its points at once
        try:
            city_map = city_maps[str(city)]
        except (KeyError, AdmbenchError) as exc:
            raise AdmbenchError(f"no map for city {str(city)!r} ({exc})") from exc
        sel = city_arr == city
        pts = kept[sel].reshape(-1, 2)
        on[sel] = np.asarray(city_map.on_drivable_area(pts), dtype=bool).reshape(-1, kk, h)
    return on.all(axis=2).sum(axis=1) / kk


def drivable_area_compliance(
    forecasts_city: np.ndarray,
    cities: Sequence[str],
    city_maps: Mapping[str, DrivableAreaMap],
    k: int = MAX_GUESSES,
    probabilities: np.ndarray | None = None,
) -> float:
    """Mean DAC over scenes (see :func:`per_scene_dac`); forecasts must be in the city frame."""
    per = per_scene_dac(forecasts_city, cities, city_maps, k, probabilities)
    if per.size == 0:
        raise AdmbenchError("no scenes to evaluate")
    return float(per.mean())


def leaderboard_metrics(
    forecasts: np.ndarray,
    ground_truth: np.ndarray,
    probabilities: np.ndarray | None = None,
    ks: Sequence[int] = LEADERBOARD_KS,
    horizon: int = HORIZON,
    miss_threshold: float = MISS_THRESHOLD,
) -> dict[int, dict[str, float]]:
    """:func:`forecasting_metrics` at each K the leaderboard reported (top-K by probability when
    probabilities are given, else the first K): ``{K: {metric: value}}``."""
    return {int(k): forecasting_metrics(forecasts, ground_truth, probabilities, int(k), horizon, miss_threshold)
            for k in ks}
