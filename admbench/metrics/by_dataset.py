"""Which official definitions score a dataset's forecasts: Argoverse 1's or Argoverse 2's, as the
dataset's adapter names them (:attr:`admbench.datasets.base.Dataset.metrics`).

Evaluation (:mod:`admbench.evaluation.score`) and training validation
(:mod:`admbench.training.validate`) call these, so a dataset's metric names, its leaderboard K and
its per-actor values are chosen in one place. The definitions themselves stay in
:mod:`admbench.metrics.argoverse1` and :mod:`admbench.metrics.argoverse2`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError
from admbench.metrics import argoverse1, argoverse2
from admbench.metrics.argoverse1 import MISS_THRESHOLD

# the definitions an adapter's ``metrics`` names
MODULES = {"argoverse1": argoverse1, "argoverse2": argoverse2}
# one line for reports: whose definitions the numbers follow, by the adapter's ``metrics``
DEFINITIONS = {
    "argoverse1": "Official Argoverse 1 definitions (argoverse-api): minADE is the ADE of the min-FDE forecast.",
    "argoverse2": "Official Argoverse 2 definitions (av2's challenge script): minADE is the smallest ADE of the "
                  "K (the default, as the challenge); minADE@FDE is the ADE of the min-FDE forecast (QCNet's); "
                  "brier-minFDE normalises the probabilities over the forecasts given.",
}


# the evaluation summary's line (Argoverse 1's sentence as it always was)
SUMMARY_DEFINITIONS = {
    "argoverse1": "Official Argoverse 1 definitions; K = top-K by probability.",
    "argoverse2": DEFINITIONS["argoverse2"] + " K = top-K by probability (K=1: the most probable forecast).",
}


def definitions(dataset: str) -> Any:
    """The module of the definitions that score ``dataset`` (:data:`MODULES`)."""
    return MODULES[get_dataset(dataset).metrics]


def definitions_note(dataset: str) -> str:
    """One line for a report: whose definitions ``dataset``'s numbers follow."""
    return DEFINITIONS[get_dataset(dataset).metrics]


def summary_definitions(dataset: str) -> str:
    """The evaluation summary's line on the definitions and the meaning of K."""
    return SUMMARY_DEFINITIONS[get_dataset(dataset).metrics]


def masks_gaps(dataset: str) -> bool:
    """Whether ``dataset``'s definitions score a forecast actor with missing future steps (Argoverse 2's,
    QCNet's rule) rather than only actors with the whole future (Argoverse 1's)."""
    return definitions(dataset) is argoverse2


def leaderboard_ks(dataset: str, k: int) -> tuple[int, ...]:
    """The leaderboard's K (AV1: 1, 3, 6; AV2: 1, 6) that fit under the model's K, and K itself."""
    board = definitions(dataset).LEADERBOARD_KS
    return tuple(sorted({kk for kk in board if kk <= k} | {k}))


def metric_names(dataset: str, ranked: bool) -> tuple[str, ...]:
    """The per-actor metrics of ``dataset`` (with the probability-aware ones when ``ranked``)."""
    mod = definitions(dataset)
    return mod.METRIC_NAMES + (mod.PROB_METRIC_NAMES if ranked else ())


def per_actor_metrics(dataset: str, forecasts: np.ndarray, ground_truth: np.ndarray,
                      probabilities: np.ndarray | None, k: int,
                      miss_threshold: float = MISS_THRESHOLD,
                      valid: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per-actor values of :func:`metric_names` plus ``best_index`` (the min-FDE forecast), by the
    dataset's official definitions (AV1 on its 30-step horizon, AV2 on its 60 steps). ``valid``
    [A, F] marks the future steps that exist (AV2: QCNet's rule for gaps; AV1 scores full futures
    only, so it must be None or all True there)."""
    if definitions(dataset) is argoverse2:
        return argoverse2.per_scenario_metrics(forecasts, ground_truth, probabilities, k=k,
                                               miss_threshold=miss_threshold, valid=valid)
    if valid is not None and not np.asarray(valid, dtype=bool).all():
        raise AdmbenchError("Argoverse 1 metrics score complete futures only")
    return argoverse1.per_scene_metrics(forecasts, ground_truth, probabilities, k=k, miss_threshold=miss_threshold)
