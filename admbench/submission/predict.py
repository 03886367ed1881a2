"""``admbench submit``: a checkpoint's forecasts for a split, written as a leaderboard h5."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from admbench.inference.options import PredictOptions


def write_submission_for_checkpoint(
    checkpoint: str | Path,
    shards: str | Path,
    out: str | Path,
    split: str = "test",
    opts: PredictOptions | None = None,
) -> Path:
    """The focal AGENT's K forecasts (city frame, probabilities renormalised to sum to 1) for every
    scene of ``split``, written as a leaderboard h5 to ``out``."""
    from admbench.core.device import resolve_device
    from admbench.core.progress import progress_bar
    from admbench.inference.load import load_model_or_baseline
    from admbench.inference.predict import predict
    from admbench.shards.shardset import ShardSet
    from admbench.submission.argoverse1_h5 import write_submission_h5

    opts = opts or PredictOptions()
    opts.agents = "focal"
    opts.device = resolve_device(opts.device)
    opts.check()  # a bad option is reported before any input is read
    shardset = ShardSet.open(shards)
    model, _ = load_model_or_baseline(checkpoint, opts.device, shards=shardset)
    with progress_bar(shardset.num_scenes(split), f"predict {split}") as bar:
        pred = predict(model, shardset.iter_scenes(split), opts, progress=bar.update)
    order = np.argsort(pred.seq_id, kind="stable")
    traj = {int(pred.seq_id[i]): pred.trajectories[i] for i in order}
    probs = None
    if pred.probabilities is not None:
        p = pred.probabilities / pred.probabilities.sum(axis=1, keepdims=True)
        probs = {int(pred.seq_id[i]): p[i] for i in order}
    return write_submission_h5(traj, probs, out)
