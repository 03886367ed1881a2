"""Argoverse 2 single-agent forecasting metrics, as the official challenge scored them.

The per-trajectory definitions are those of av2's ``av2.datasets.motion_forecasting.eval.metrics``
(``compute_ade``, ``compute_fde``, ``compute_is_missed_prediction``, ``compute_brier_fde`` and
``compute_brier_ade`` with ``normalize=True``); how they are combined per track is the challenge's
evaluation script (``compute_track_results``), the one released with the test annotations. For each
scenario's focal track with M forecasts:

1. the forecasts are ordered by descending probability (av2's ``ChallengeSubmission.from_parquet``
   sorts the rows so); without probabilities, the given order is kept. admbench sorts *stably*, so
   equal probabilities keep the given order; the official pandas sort is not stable, so a tie at the
   top between different trajectories makes the official K=1 undefined (``submit validate`` flags it);
2. K=1 is the first, i.e. the most probable, forecast: minADE/minFDE/MR at K=1 are its ADE, FDE
   and miss;
3. at K (6 on the leaderboard) the first ``min(K, M)`` forecasts compete: minFDE is their smallest
   FDE (ties go to the first), MR is whether that FDE is ``> miss_threshold`` (strict, 2.0 m);
4. minADE has two readings in use, and both are returned:

   * ``minADE``: the smallest ADE over the K forecasts, independently of FDE. This is what the
     challenge script reports and what admbench's reports call minADE (the default);
   * ``minADE@FDE``: the ADE of the min-FDE forecast, as QCNet's ``MinADE`` (and Argoverse 1) compute
     it. It is never below ``minADE`` and equals it when one forecast is best on both;

5. brier-minFDE is the min-FDE forecast's FDE plus ``(1 - p)²``, brier-minADE the min-ADE forecast's
   ADE plus ``(1 - p)²``, with p that forecast's probability *normalised over all M forecasts given*
   (``normalize=True`` divides by the sum of every probability the track has, not only the top K;
   the two agree whenever M == K, which ``submit validate`` requires). Probabilities outside [0, 1]
   are an error, as in av2; probabilities that sum to 0 give NaN brier values, as in av2;
6. every value is the mean over scenarios (the script rounds the means to 4 decimals for display).

**Futures with gaps.** The challenge script scores complete 60-step futures (av2's functions take
no mask, and its test annotations hold a full focal track). A val focal track can miss steps
(github.com/argoverse/av2-api/issues/47 and /209); given a per-step ``valid`` mask, the rule is QCNet's
(``metrics/min_ade.py``, ``min_fde.py``, ``mr.py``, ``brier.py`` with ``valid_filter``'s
``keep_invalid_final_step=True``): ADE is the mean distance over the valid steps, FDE the distance
at the *last valid* step, a miss is that FDE above the threshold, and brier-minFDE adds
``(1 - p)²`` to that FDE. A track without a single valid future step has no value and must be left
out by the caller (:func:`admbench.evaluation.score.score` does, and counts it). On complete futures
the values are the challenge's to the bit (the masked path is not taken).

Everything is vectorised over scenarios ([S, M, H, 2] arrays) in float64;
tests/test_metrics_av2.py checks it against av2's own functions, combined as the challenge script
does, to 1e-9 on random and degenerate inputs.
"""

from __future__ import annotations

import numpy as np

from admbench.errors import AdmbenchError
from admbench.metrics.argoverse1 import MISS_THRESHOLD, point_distances, prune
from admbench.scene.spec import ARGOVERSE2

HORIZON = ARGOVERSE2.num_future  # AV2: 50 observed + 60 future steps at 10 Hz
# MISS_THRESHOLD (2.0 m) is av2's compute_is_missed_prediction default and the leaderboard setting, the
# same value as Argoverse 1's: one definition, in metrics.argoverse1.
MAX_GUESSES = 6
LEADERBOARD_KS = (6, 1)

METRIC_NAMES = ("minADE", "minADE@FDE", "minFDE", "MR")
PROB_METRIC_NAMES = ("brier-minFDE", "brier-minADE")
DEFAULT_MINADE = "minADE"  # the challenge's reading; "minADE@FDE" is QCNet's

# The challenge script's summary, in its order: (column, metric, K).
LEADERBOARD_COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("minFDE (K=6)", "minFDE", 6),
    ("minFDE (K=1)", "minFDE", 1),
    ("minADE (K=6)", "minADE", 6),
    ("minADE (K=1)", "minADE", 1),
    ("MR (K=6)", "MR", 6),
    ("MR (K=1)", "MR", 1),
    ("brier-minFDE (K=6)", "brier-minFDE", 6),
    ("brier-minADE (K=6)", "brier-minADE", 6),
)
QCNET_COLUMN = ("minADE@FDE (K=6)", "minADE@FDE", 6)  # not a leaderboard column: QCNet's minADE


def _check(forecasts: np.ndarray, ground_truth: np.ndarray, probabilities: np.ndarray | None, k: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    f = np.asarray(forecasts, dtype=np.float64)
    if f.ndim != 4 or f.shape[-1] != 2 or f.shape[1] < 1 or f.shape[2] < 1:
        raise AdmbenchError(f"forecasts must be [S, M>=1, H>=1, 2], got shape {list(f.shape)}")
    gt = np.asarray(ground_truth, dtype=np.float64)
    if gt.shape != (f.shape[0], f.shape[2], 2):
        raise AdmbenchError(f"ground truth must be [S, H, 2] = {[f.shape[0], f.shape[2], 2]}, got {list(gt.shape)}")
    if k < 1:
        raise AdmbenchError(f"k must be >= 1, got {k}")
    p = None
    if probabilities is not None:
        p = np.asarray(probabilities, dtype=np.float64)
        if p.shape != f.shape[:2]:
            raise AdmbenchError(f"probabilities must be [S, M] = {list(f.shape[:2])}, got {list(p.shape)}")
        if not np.isfinite(p).all():
            raise AdmbenchError("probabilities must be finite")
        if np.any((p < 0.0) | (p > 1.0)):  # av2's _compute_brier_score raises on these
            raise AdmbenchError("a forecast probability falls outside [0, 1]")
    return f, gt, p


def _check_valid(valid: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """The per-step mask [S, H] as bool, or None when every step is valid (the challenge's path)."""
    if valid is None:
        return None
    v = np.asarray(valid, dtype=bool)
    if v.shape != shape:
        raise AdmbenchError(f"the ground-truth valid mask must be [S, H] = {list(shape)}, got {list(v.shape)}")
    if not v.any(axis=1).all():
        row = int(np.flatnonzero(~v.any(axis=1))[0])
        raise AdmbenchError(f"scenario {row} has no valid future step to score (leave it out of the metrics)")
    return None if v.all() else v


def per_scenario_metrics(
    forecasts: np.ndarray,
    ground_truth: np.ndarray,
    probabilities: np.ndarray | None = None,
    k: int = MAX_GUESSES,
    miss_threshold: float = MISS_THRESHOLD,
    valid: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Per-scenario values whose means are :func:`forecasting_metrics`.

    ``forecasts`` [S, M, H, 2], ``ground_truth`` [S, H, 2], ``probabilities`` [S, M] or None,
    ``valid`` [S, H] or None (every step valid; see "Futures with gaps" in the module docstring). Keys
    (each [S]): ``minADE``, ``minADE@FDE``, ``minFDE``, ``MR`` (0/1), ``best_index`` (the min-FDE
    forecast's index in the *input* order) and, with probabilities, ``best_probability`` (normalised),
    ``brier-minFDE`` and ``brier-minADE``."""
    f, gt, p = _check(forecasts, ground_truth, probabilities, k)
    v = _check_valid(valid, gt.shape[:2])
    s = f.shape[0]
    # the top min(K, M) by descending probability, stable (ties keep the given order): the same
    # selection as Argoverse 1's; its renormalisation over the top K is not AV2's, so it is not used
    kept, _, order = prune(f, p, k)  # [S, K', H, 2], [S, K']
    dist = point_distances(kept, gt)  # [S, K', H]
    rows = np.arange(s)
    if v is None:
        fde_all = dist[:, :, -1]
        ade_all = dist.mean(axis=2)
    else:  # QCNet's rule: ADE over the valid steps, FDE at the last valid one
        last = v.shape[1] - 1 - np.argmax(v[:, ::-1], axis=1)  # [S]
        fde_all = dist[rows, :, last]
        ade_all = np.where(v[:, None], dist, 0.0).sum(axis=2) / v.sum(axis=1)[:, None]
    fde_idx = np.argmin(fde_all, axis=1)  # first minimum, as np.argmin in the challenge script
    ade_idx = np.argmin(ade_all, axis=1)
    fde = fde_all[rows, fde_idx]
    out: dict[str, np.ndarray] = {
        "minADE": ade_all[rows, ade_idx],
        "minADE@FDE": ade_all[rows, fde_idx],
        "minFDE": fde,
        "MR": (fde > miss_threshold).astype(np.float64),
        "best_index": np.asarray(order[rows, fde_idx], dtype=np.int64),
    }
    if p is not None:
        with np.errstate(divide="ignore", invalid="ignore"):  # a zero sum gives NaN, as av2 does
            pn = np.take_along_axis(p, order, axis=1) / p.sum(axis=1, keepdims=True)
        p_fde, p_ade = pn[rows, fde_idx], pn[rows, ade_idx]
        out.update({
            "best_probability": p_fde,
            "brier-minFDE": fde + (1.0 - p_fde) ** 2,
            "brier-minADE": out["minADE"] + (1.0 - p_ade) ** 2,
        })
    return out


def forecasting_metrics(
    forecasts: np.ndarray,
    ground_truth: np.ndarray,
    probabilities: np.ndarray | None = None,
    k: int = MAX_GUESSES,
    miss_threshold: float = MISS_THRESHOLD,
    valid: np.ndarray | None = None,
) -> dict[str, float]:
    """Means over scenarios of :func:`per_scenario_metrics`: minADE, minADE@FDE, minFDE, MR and, with
    probabilities, brier-minFDE and brier-minADE. Any rigid frame gives the same values."""
    per = per_scenario_metrics(forecasts, ground_truth, probabilities, k, miss_threshold, valid)
    if per["minFDE"].size == 0:
        raise AdmbenchError("no scenarios to evaluate")
    names = METRIC_NAMES + (PROB_METRIC_NAMES if probabilities is not None else ())
    return {name: float(per[name].mean()) for name in names}


def leaderboard_metrics(
    forecasts: np.ndarray,
    ground_truth: np.ndarray,
    probabilities: np.ndarray | None = None,
    miss_threshold: float = MISS_THRESHOLD,
) -> dict[str, float]:
    """The challenge's summary columns (``LEADERBOARD_COLUMNS``, unrounded) plus QCNet's
    ``minADE@FDE (K=6)``; the brier columns need probabilities."""
    at = {k: forecasting_metrics(forecasts, ground_truth, probabilities, k, miss_threshold) for k in LEADERBOARD_KS}
    out = {}
    for column, name, k in (*LEADERBOARD_COLUMNS, QCNET_COLUMN):
        if name in at[k]:
            out[column] = at[k][name]
    return out


def challenge_round(value: float) -> float:
    """The challenge's display rounding (``np.around(mean, decimals=4)``)."""
    return float(np.around(value, decimals=4))
