"""``admbench submit``: a checkpoint's forecasts for a split, written as the benchmark's file: a
leaderboard h5 from Argoverse 1 shards, the challenge Parquet from Argoverse 2 shards."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from admbench.errors import AdmbenchError
from admbench.inference.options import PredictOptions
from admbench.inference.predict import Predictions
from admbench.submission.forecasts import challenge_predictions, focal_tracks, normalised_probabilities
from admbench.submission.formats import for_dataset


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
    # a copy (the caller's options stay as given): the focal track, on the resolved device
    opts = replace(opts, agents="focal", device=resolve_device(opts.device))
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
    fmt = for_dataset(dataset)
    if Path(out).suffix.lower() not in fmt.suffixes:
        raise AdmbenchError(f"{dataset} shards give {fmt.what}: the output must end in {' or '.join(fmt.suffixes)}",
                            out)


def write_predictions(pred: Predictions, out: str | Path) -> Path:
    """``pred`` as its benchmark's file: the challenge Parquet (AV2) or the leaderboard h5 (AV1)."""
    check_suffix(pred.dataset, out)
    return for_dataset(pred.dataset).write(pred, out)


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


__all__ = ["challenge_predictions", "check_suffix", "checkpoint_predictions", "focal_tracks",
           "normalised_probabilities", "write_predictions", "write_submission_for_checkpoint"]
