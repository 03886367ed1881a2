"""Argoverse 1 leaderboard files: write, validate, read back and score locally.

The layout is that of argoverse-api's ``generate_forecasting_h5`` (``evaluation/competition_util.py``,
``../shared/reference/argoverse1.md`` section 6): one HDF5 dataset ``argoverse_forecasting`` holding a
float64 array with one row per (sequence, trajectory, step), in that order, and the columns
``[seq_id, x, y, p]`` (``[seq_id, x, y]`` without probabilities; p repeated on the 30 rows of its
trajectory). x and y pass through float32 before being stacked as float64, exactly as the official
writer's ``np.float32(x)`` does; the dataset is gzip level 9 with h5py's automatic chunking.

The EvalAI server that scored these files is gone (github.com/argoverse/argoverse-api/issues/361), so a file is no longer
a leaderboard entry; it is still the interchange format other Argoverse 1 code reads, and
:func:`score_submission` scores one locally against ground truth held in a shard directory.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from admbench.errors import AdmbenchError
from admbench.scene.contract import NUM_FUTURE, NUM_HISTORY

DATASET = "argoverse_forecasting"
NUM_MODES = 6  # what the leaderboard scored: top 6 by probability
PROB_TOLERANCE = 1e-3


def _rows(trajectories: Mapping[int, np.ndarray], probabilities: Mapping[int, np.ndarray] | None
          ) -> np.ndarray:
    """The official row array [R, 3|4] float64, in the mapping's iteration order (as the official loop)."""
    if not trajectories:
        raise AdmbenchError("no sequences to write")
    keys, counts, blocks, probs = [], [], [], []
    for key, value in trajectories.items():
        if isinstance(key, bool) or not isinstance(key, int | np.integer):
            raise AdmbenchError(f"sequence id {key!r} is not an int")
        arr = np.asarray(value)
        if arr.ndim != 3 or arr.shape[1:] != (NUM_FUTURE, 2) or arr.shape[0] < 1:
            raise AdmbenchError(f"sequence {key}: trajectories must be (n>=1, 30, 2), got {arr.shape}")
        keys.append(int(key))
        counts.append(arr.shape[0])
        blocks.append(arr.reshape(-1, 2))
        if probabilities is not None:
            if key not in probabilities:
                raise AdmbenchError(f"sequence {key}: no probabilities")
            p = np.asarray(probabilities[key]).reshape(-1)
            if p.shape[0] != arr.shape[0]:
                raise AdmbenchError(f"sequence {key}: {p.shape[0]} probabilities for {arr.shape[0]} trajectories")
            probs.append(p)
    counts_arr = np.asarray(counts, dtype=np.int64)
    seq = np.repeat(np.asarray(keys, dtype=np.float64), counts_arr * NUM_FUTURE)
    xy = np.concatenate(blocks).astype(np.float32).astype(np.float64)  # the official np.float32(x)
    cols = [seq[:, None], xy]
    if probabilities is not None:
        cols.append(np.repeat(np.concatenate(probs).astype(np.float64), NUM_FUTURE)[:, None])
    return np.concatenate(cols, axis=1)


def write_submission_h5(
    trajectories: Mapping[int, np.ndarray],
    probabilities: Mapping[int, np.ndarray] | None,
    path: str | Path,
) -> Path:
    """Write ``{seq_id: (n, 30, 2) city-frame trajectories}`` (+ ``{seq_id: n probabilities}``) to ``path``
    in the official layout; written under a temporary name and renamed when complete."""
    import h5py

    from admbench.core.atomic import write_atomic

    rows = _rows(trajectories, probabilities)

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as hf:
            hf.create_dataset(DATASET, data=rows, compression="gzip", compression_opts=9)

    return write_atomic(Path(path), write)


def read_submission(path: str | Path) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray] | None]:
    """Read a file back into ``({seq_id: (n, 30, 2)}, {seq_id: (n,)} | None)``; raises AdmbenchError when
    the file is not a readable submission (use :func:`validate_submission` for the full list of problems)."""
    rows = _load_rows(path)
    if rows.ndim != 2 or rows.shape[1] not in (3, 4) or rows.shape[0] % NUM_FUTURE:
        raise AdmbenchError(f"dataset {DATASET} has shape {list(rows.shape)}, not [30*n, 3|4]", path)
    seq = rows[:, 0]
    starts = np.flatnonzero(np.r_[True, seq[1:] != seq[:-1]])
    ends = np.r_[starts[1:], len(seq)]
    ids = seq[starts].astype(np.int64)
    if len(np.unique(ids)) != len(ids):
        raise AdmbenchError("a sequence id appears in more than one run of rows", path)
    if np.any((ends - starts) % NUM_FUTURE):
        raise AdmbenchError("a sequence has a row count that is not a multiple of 30", path)
    traj = {int(i): rows[a:b, 1:3].reshape(-1, NUM_FUTURE, 2) for i, a, b in zip(ids, starts, ends)}
    probs = None
    if rows.shape[1] == 4:
        probs = {int(i): rows[a:b:NUM_FUTURE, 3].copy() for i, a, b in zip(ids, starts, ends)}
    return traj, probs


def _load_rows(path: str | Path) -> np.ndarray:
    import h5py

    path = Path(path)
    if not path.is_file():
        raise AdmbenchError("no such file", path)
    try:
        with h5py.File(path, "r") as hf:
            if DATASET not in hf or not isinstance(hf[DATASET], h5py.Dataset):
                raise AdmbenchError(f"no dataset {DATASET!r} (found {sorted(hf.keys())})", path)
            return hf[DATASET][()]
    except OSError as exc:
        raise AdmbenchError(f"not a readable HDF5 file ({exc})", path) from exc


def _ids(values: Iterable[int], limit: int = 10) -> str:
    vals = sorted(int(v) for v in values)
    more = f", ... ({len(vals)} in all)" if len(vals) > limit else ""
    return ", ".join(str(v) for v in vals[:limit]) + more


def validate_submission(
    path: str | Path,
    expected_seq_ids: Iterable[int] | None,
    num_modes: int = NUM_MODES,
    require_probabilities: bool = True,
) -> list[str]:
    """Every problem with a submission file, one message each (empty list: the file is good).

    Checks the dataset name and the absence of anything else, a 2-D float64 array with 4 columns
    (3 allowed with ``require_probabilities=False``), finite values, integer sequence ids each in one
    run of exactly ``num_modes`` x 30 rows, no missing/unexpected/duplicate ids against
    ``expected_seq_ids`` (None: skip that check), and probabilities constant over each trajectory,
    within [0, 1] and summing to 1 within 1e-3 per sequence."""
    import h5py

    path = Path(path)
    if not path.is_file():
        return ["no such file"]
    problems: list[str] = []
    try:
        with h5py.File(path, "r") as hf:
            names = sorted(hf.keys())
            if DATASET not in hf or not isinstance(hf[DATASET], h5py.Dataset):
                return [f"no dataset {DATASET!r} (found {names})"]
            extra = [n for n in names if n != DATASET]
            if extra:
                problems.append(f"unexpected objects beside {DATASET!r}: {extra}")
            ds = hf[DATASET]
            if ds.dtype != np.float64:
                problems.append(f"dataset dtype is {ds.dtype}, expected float64")
            if ds.ndim != 2:
                return [*problems, f"dataset has {ds.ndim} dimensions {list(ds.shape)}, expected [rows, 4]"]
            rows = np.asarray(ds[()], dtype=np.float64)
    except OSError as exc:
        return [f"not a readable HDF5 file ({exc})"]
    ncols = rows.shape[1]
    if ncols == 3:
        if require_probabilities:
            problems.append("3 columns [seq_id, x, y]: no probability column (expected [seq_id, x, y, p])")
    elif ncols != 4:
        return [*problems, f"{ncols} columns, expected 4 [seq_id, x, y, p]"]
    if rows.shape[0] == 0:
        return [*problems, "no rows"]
    finite = np.isfinite(rows)
    if not finite.all():
        bad = np.flatnonzero(~finite.all(axis=1))
        problems.append(f"{len(bad)} rows hold non-finite values (first row {int(bad[0])})")
    seq = rows[:, 0]
    if not np.all(np.isfinite(seq)) or np.any(seq != np.round(seq)):
        problems.append("column 0 holds sequence ids that are not integers")
        return problems
    starts = np.flatnonzero(np.r_[True, seq[1:] != seq[:-1]])
    ends = np.r_[starts[1:], len(seq)]
    run_ids = seq[starts].astype(np.int64)
    uniq, first, counts = np.unique(run_ids, return_index=True, return_counts=True)
    if np.any(counts > 1):
        problems.append(f"sequence ids in more than one run of rows (duplicated): {_ids(uniq[counts > 1])}")
    lengths = ends - starts
    want = num_modes * NUM_FUTURE
    wrong = run_ids[lengths != want]
    if wrong.size:
        problems.append(f"{wrong.size} sequences without exactly {num_modes}x30 = {want} rows: {_ids(wrong)}")
    if expected_seq_ids is not None:
        expected = np.unique(np.fromiter((int(v) for v in expected_seq_ids), dtype=np.int64))
        missing = np.setdiff1d(expected, uniq)
        unexpected = np.setdiff1d(uniq, expected)
        if missing.size:
            problems.append(f"{missing.size} expected sequence ids missing: {_ids(missing)}")
        if unexpected.size:
            problems.append(f"{unexpected.size} unexpected sequence ids: {_ids(unexpected)}")
    if ncols == 4:
        problems.extend(_probability_problems(rows, starts, ends, run_ids, lengths))
    return problems


def _probability_problems(rows: np.ndarray, starts: np.ndarray, ends: np.ndarray, run_ids: np.ndarray,
                          lengths: np.ndarray) -> list[str]:
    problems = []
    p = rows[:, 3]
    if np.any((p < 0) | (p > 1)):
        problems.append(f"probabilities outside [0, 1]: {_ids(np.unique(rows[(p < 0) | (p > 1), 0]))}")
    whole = lengths % NUM_FUTURE == 0  # trajectory structure is only defined for whole 30-row blocks
    if whole.all():
        blocks = p.reshape(-1, NUM_FUTURE)
        varying = np.flatnonzero(np.any(blocks != blocks[:, :1], axis=1))
        if varying.size:
            traj_seq = rows[::NUM_FUTURE, 0]
            problems.append(f"probability not constant over a trajectory's 30 rows: {_ids(np.unique(traj_seq[varying]))}")
        sums = np.add.reduceat(blocks[:, 0], starts // NUM_FUTURE)
    else:
        sums = np.add.reduceat(p, starts) / NUM_FUTURE
    off = np.abs(sums - 1.0) > PROB_TOLERANCE
    if np.any(off):
        problems.append(f"probabilities not summing to 1 (within {PROB_TOLERANCE}): {_ids(np.unique(run_ids[off]))}")
    return problems


def ground_truth_from_shards(shards: str | Path, split: str = "val", seq_ids: Sequence[int] | None = None
                             ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(seq_ids [S], focal AGENT futures in the city frame [S, 30, 2] float64, cities)`` for a split
    that has futures (train/val/sample)."""
    from admbench.shards.shardset import ShardSet

    scenes = ShardSet.open(shards).load_scenes(split, seq_ids=seq_ids)
    if not scenes:
        raise AdmbenchError(f"no scenes in split {split!r}", shards)
    if any(len(s.timestamps) != NUM_HISTORY + NUM_FUTURE for s in scenes):
        raise AdmbenchError(f"split {split!r} has no futures to score against (the test split never does)", shards)
    ids = np.array([s.seq_id for s in scenes], dtype=np.int64)
    gt = np.stack([s.city_positions[s.agent_index, NUM_HISTORY:] for s in scenes]).astype(np.float64)
    return ids, gt, [s.city for s in scenes]


def score_submission(
    path: str | Path,
    shards: str | Path,
    split: str = "val",
    ks: Sequence[int] = (1, 3, 6),
    city_maps: Mapping[str, object] | None = None,
    num_modes: int = NUM_MODES,
) -> dict[int, dict[str, float]]:
    """Score a submission file against the focal agents' futures in ``shards/<split>`` with the official
    metrics at each K (top-K by probability when the file has them), plus DAC when ``city_maps``
    (``{city: map with on_drivable_area}``) is given. Raises AdmbenchError listing the file's problems."""
    from admbench.metrics.argoverse1 import leaderboard_metrics, per_scene_dac

    ids, gt, cities = ground_truth_from_shards(shards, split)
    problems = validate_submission(path, ids.tolist(), num_modes=num_modes, require_probabilities=False)
    if problems:
        raise AdmbenchError("invalid submission: " + "; ".join(problems), path)
    traj, probs = read_submission(path)
    forecasts = np.stack([traj[int(i)] for i in ids])
    p = None if probs is None else np.stack([probs[int(i)] for i in ids])
    results = leaderboard_metrics(forecasts, gt, p, ks=ks)
    if city_maps is not None:
        from admbench.evaluation.score import check_map_covers

        check_map_covers(ids, cities, gt, city_maps)
        for k, res in results.items():
            res["DAC"] = float(per_scene_dac(forecasts, cities, city_maps, k=k, probabilities=p).mean())
    return results
