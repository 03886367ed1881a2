"""``admbench submit``: a checkpoint's forecasts for a split, written as the benchmark's file: a
leaderboard h5 from Argoverse 1 shards, the challenge Parquet from Argoverse 2 shards."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from admbench.errors import AdmbenchError
from admbench.inference.options import PredictOptions
from admbench.inference.predict import Predictions
from admbench.scene.spec import ARGOVERSE2

SUFFIXES = {"argoverse1": (".h5", ".hdf5"), "argoverse2": (".parquet",)}


def checkpoint_predictions(
    checkpoint: str | Path,
    shards: str | Path,
    split: str = "test",
    opts: PredictOptions | None = None,
    out: str | Path | None = None,
) -> Predictions:
    """The focal track's K forecasts (city frame, by descending probability) for every scene of
    ``split``; with ``out``, a file suffix that does not fit the shards' dataset is refused first."""
    from admbench.core.device import resolve_device
    from admbench.core.progress import progress_bar
    from admbench.inference.load import load_model_or_baseline
    from admbench.inference.predict import predict
    from admbench.shards.shardset import ShardSet

    opts = opts or PredictOptions()
    opts.agents = "focal"
    opts.device = resolve_device(opts.device)
    opts.check()  # a bad option is reported before any input is read
    shardset = ShardSet.open(shards)
    if out is not None:
        check_suffix(shardset.options.dataset, out)
    model, _ = load_model_or_baseline(checkpoint, opts.device, shards=shardset)
    shardset.verify_files([split])  # a corrupt shard is refused before the first batch
    with progress_bar(shardset.num_scenes(split), f"predict {split}") as bar:
        pred = predict(model, shardset.iter_scenes(split), opts, progress=bar.update)
    pred.require_finite(getattr(model, "name", type(model).__name__), checkpoint)  # never a NaN in a submission
    return pred


def check_suffix(dataset: str, out: str | Path) -> None:
    """Refuse an output name of the other benchmark's format (an h5 from AV2 shards, a Parquet from AV1)."""
    want = SUFFIXES[dataset]
    if Path(out).suffix.lower() not in want:
        what = "the Argoverse 2 challenge Parquet" if dataset == ARGOVERSE2.name else "an Argoverse 1 leaderboard h5"
        raise AdmbenchError(f"{dataset} shards give {what}: the output must end in {' or '.join(want)}", out)


def normalised_probabilities(pred: Predictions) -> np.ndarray:
    """[A, K] probabilities summing to 1 per actor (uniform for a model that does not rank)."""
    if pred.probabilities is None:
        k = pred.trajectories.shape[1]
        return np.full(pred.trajectories.shape[:2], 1.0 / k)
    return pred.probabilities / pred.probabilities.sum(axis=1, keepdims=True)


def challenge_predictions(pred: Predictions) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """``{scenario_id: {focal track id: ((K, 60, 2), (K,))}}`` as
    :func:`admbench.submission.argoverse2_parquet.write_submission_parquet` takes it."""
    if pred.dataset != ARGOVERSE2.name or pred.scenario_id is None:
        raise AdmbenchError(f"a challenge Parquet needs Argoverse 2 predictions, these are {pred.dataset}'s")
    probs = normalised_probabilities(pred)
    out: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for i in np.flatnonzero(pred.is_focal):
        out.setdefault(str(pred.scenario_id[i]), {})[str(pred.track_id[i])] = (pred.trajectories[i], probs[i])
    return out


def focal_tracks(pred: Predictions) -> dict[str, set[str]]:
    """``{scenario_id: {focal track id}}`` of the predicted scenes (what the file must cover)."""
    return {sid: set(tracks) for sid, tracks in challenge_predictions(pred).items()}


def write_predictions(pred: Predictions, out: str | Path) -> Path:
    """``pred`` as its benchmark's file: the challenge Parquet (AV2) or the leaderboard h5 (AV1)."""
    check_suffix(pred.dataset, out)
    if pred.dataset == ARGOVERSE2.name:
        from admbench.submission.argoverse2_parquet import write_submission_parquet

        return write_submission_parquet(challenge_predictions(pred), out)
    from admbench.submission.argoverse1_h5 import write_submission_h5

    order = np.argsort(pred.seq_id, kind="stable")
    traj = {int(pred.seq_id[i]): pred.trajectories[i] for i in order}
    probs = None
    if pred.probabilities is not None:
        p = normalised_probabilities(pred)
        probs = {int(pred.seq_id[i]): p[i] for i in order}
    return write_submission_h5(traj, probs, out)


def write_submission_for_checkpoint(
    checkpoint: str | Path,
    shards: str | Path,
    out: str | Path,
    split: str = "test",
    opts: PredictOptions | None = None,
) -> Path:
    """The focal track's K forecasts (city frame, probabilities renormalised to sum to 1) for every
    scene of ``split``, written to ``out``: a leaderboard h5 (AV1 shards) or the challenge Parquet
    (AV2 shards)."""
    return write_predictions(checkpoint_predictions(checkpoint, shards, split, opts, out=out), out)
