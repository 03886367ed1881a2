"""A model's predictions in the shapes the submission files take: probabilities that sum to 1, and
the challenge's ``{scenario_id: {focal track id: (trajectories, probabilities)}}``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError

if TYPE_CHECKING:
    from admbench.inference.predict import Predictions


def normalised_probabilities(pred: Predictions) -> np.ndarray:
    """[A, K] probabilities summing to 1 per actor (uniform for a model that does not rank)."""
    if pred.probabilities is None:
        k = pred.trajectories.shape[1]
        return np.full(pred.trajectories.shape[:2], 1.0 / k)
    return pred.probabilities / pred.probabilities.sum(axis=1, keepdims=True)


def challenge_predictions(pred: Predictions) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """``{scenario_id: {focal track id: ((K, 60, 2), (K,))}}`` as
    :func:`admbench.submission.argoverse2_parquet.write_submission_parquet` takes it."""
    if get_dataset(pred.dataset).submission != "parquet" or pred.scenario_id is None:
        raise AdmbenchError(f"a challenge Parquet needs Argoverse 2 predictions, these are {pred.dataset}'s")
    probs = normalised_probabilities(pred)
    out: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for i in np.flatnonzero(pred.is_focal):
        out.setdefault(str(pred.scenario_id[i]), {})[str(pred.track_id[i])] = (pred.trajectories[i], probs[i])
    return out


def focal_tracks(pred: Predictions) -> dict[str, set[str]]:
    """``{scenario_id: {focal track id}}`` of the predicted scenes (what the file must cover)."""
    return {sid: set(tracks) for sid, tracks in challenge_predictions(pred).items()}
