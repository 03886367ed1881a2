"""Argoverse 2 challenge files: write, validate and score locally against the released test annotations.

The file is the one av2's ``ChallengeSubmission.to_parquet`` writes and ``from_parquet`` reads
(``av2/datasets/motion_forecasting/eval/submission.py``, av2 0.3.6): one row per (scenario, track,
predicted mode) with the columns ``scenario_id`` (string), ``track_id`` (string), ``probability``
(double), ``predicted_trajectory_x`` and ``predicted_trajectory_y`` (list<double> of 60 city-frame
positions, the 6 s horizon at 10 Hz). The challenge scored the focal track of every test scenario
with K = 6 rows.

How av2 reads it decides what a good file is. ``from_parquet`` sorts *all* rows by descending
probability (pandas' default sort, not stable), groups them by scenario and track, and since av2 0.3
keeps *one* probability vector per scenario: the last track's. So the K probabilities must sum to 1
(``np.isclose``, else ``ValueError``) and be the same for every track of a scenario (else they are
silently replaced); the challenge's ``compute_track_results`` then takes K=1 as the first row, so a
tie at the top probability between different trajectories makes K=1 depend on the unstable sort.
:func:`validate_submission_parquet` reports each of these, and everything else that makes the file
fail or score differently from what its author meant (:data:`PROBLEM_KINDS`).

The test annotations, released when the EvalAI server closed (github.com/argoverse/av2-api/issues/323 and /336), are a
Parquet table ``scenario_id, track_id, is_focal_track, gt_trajectory_x, gt_trajectory_y`` (60
positions each); :func:`score_submission_parquet` scores the focal tracks exactly as the challenge
script does (admbench.metrics.argoverse2).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from admbench.core.atomic import write_atomic
from admbench.errors import AdmbenchError
from admbench.scene.spec import ARGOVERSE2

SUBMISSION_COLUMNS = ("scenario_id", "track_id", "probability", "predicted_trajectory_x", "predicted_trajectory_y")
ANNOTATION_COLUMNS = ("scenario_id", "track_id", "is_focal_track", "gt_trajectory_x", "gt_trajectory_y")
HORIZON = ARGOVERSE2.num_future  # 60 steps at 10 Hz
NUM_MODES = 6
# av2's __post_init__ accepts a sum s when np.isclose(1, s): |s - 1| <= atol + rtol * |s|
ISCLOSE_RTOL, ISCLOSE_ATOL = 1e-5, 1e-8

# What validate reports (one message per kind found), in the order it checks them.
PROBLEM_KINDS = (
    "unreadable file", "missing columns", "extra columns", "wrong column types", "no rows", "null values",
    "wrong horizon (list length not 60, or x and y of different lengths)", "non-finite values",
    "probabilities outside [0, 1]", "duplicate rows", "wrong number of modes per track",
    "probabilities not summing to 1 per track", "tracks of one scenario with different probabilities",
    "missing scenarios", "missing tracks", "unexpected scenarios",
    "K=1 undefined: different trajectories tie at the top probability",
)

TrackPrediction = tuple[np.ndarray, np.ndarray]  # (K, 60, 2) city-frame trajectories, (K,) probabilities
Predictions = Mapping[str, Mapping[str, TrackPrediction]]  # scenario id -> track id -> prediction


def _list_array(values: np.ndarray):
    """[R, H] float64 -> arrow list<double> with R lists of H values (no per-row Python)."""
    import pyarrow as pa

    r, h = values.shape
    offsets = pa.array(np.arange(0, (r + 1) * h, h, dtype=np.int32) if r * h < 2**31 else
                       np.arange(0, (r + 1) * h, h, dtype=np.int64))
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).reshape(-1))
    return (pa.LargeListArray if offsets.type == pa.int64() else pa.ListArray).from_arrays(offsets, flat)


def submission_table(predictions: Predictions):
    """The official table (pyarrow) for ``{scenario_id: {track_id: ((K, 60, 2), (K,))}}``.

    Probabilities are divided by their sum (av2 requires them to sum to 1 and the metrics normalise
    anyway); every track of a scenario must then carry the same K probabilities, because av2 reads
    one probability per predicted world and scenario. Raises AdmbenchError naming the first bad entry."""
    import pyarrow as pa

    scen, track, probs, xy = [], [], [], []
    for sid, tracks in predictions.items():
        if not isinstance(sid, str) or not sid:
            raise AdmbenchError(f"scenario id {sid!r} is not a non-empty string")
        if not tracks:
            raise AdmbenchError(f"scenario {sid}: no tracks")
        first: np.ndarray | None = None
        for tid, (traj, prob) in tracks.items():
            where = f"scenario {sid} track {tid}"
            if not isinstance(tid, str) or not tid:
                raise AdmbenchError(f"scenario {sid}: track id {tid!r} is not a non-empty string")
            t = np.asarray(traj, dtype=np.float64)
            p = np.asarray(prob, dtype=np.float64).reshape(-1)
            if t.ndim != 3 or t.shape[1:] != (HORIZON, 2) or t.shape[0] < 1:
                raise AdmbenchError(f"{where}: trajectories must be (K>=1, {HORIZON}, 2), got {t.shape}")
            if p.shape != (t.shape[0],):
                raise AdmbenchError(f"{where}: {p.size} probabilities for {t.shape[0]} trajectories")
            if not (np.isfinite(t).all() and np.isfinite(p).all()):
                raise AdmbenchError(f"{where}: non-finite trajectories or probabilities")
            if np.any(p < 0) or p.sum() <= 0:
                raise AdmbenchError(f"{where}: probabilities must be >= 0 with a positive sum, got {p.tolist()}")
            p = p / p.sum()
            if first is None:
                first = p
            elif not np.array_equal(p, first):
                raise AdmbenchError(f"{where}: probabilities differ from the scenario's other tracks "
                                    "(the av2 format holds one probability per predicted world and scenario)")
            scen.append(np.full(t.shape[0], sid, dtype=object))
            track.append(np.full(t.shape[0], tid, dtype=object))
            probs.append(p)
            xy.append(t)
    if not scen:
        raise AdmbenchError("no scenarios to write")
    all_xy = np.concatenate(xy)
    return pa.table({
        "scenario_id": pa.array(np.concatenate(scen), type=pa.string()),
        "track_id": pa.array(np.concatenate(track), type=pa.string()),
        "probability": pa.array(np.concatenate(probs), type=pa.float64()),
        "predicted_trajectory_x": _list_array(all_xy[..., 0]),
        "predicted_trajectory_y": _list_array(all_xy[..., 1]),
    })


def write_submission_parquet(predictions: Predictions, path: str | Path) -> Path:
    """Write the official challenge Parquet for ``predictions`` (see :func:`submission_table`) to
    ``path``, under a temporary name renamed when complete."""
    import pyarrow.parquet as pq

    table = submission_table(predictions)
    return write_atomic(Path(path), lambda tmp: pq.write_table(table, tmp))


def _read_table(path: Path, columns: Iterable[str], what: str):
    """The Parquet table at ``path``, or AdmbenchError naming the file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        raise AdmbenchError("no such file", path)
    try:
        schema = pq.read_schema(path)
        missing = [c for c in columns if c not in schema.names]
        if missing:
            raise AdmbenchError(f"not an {what}: missing columns {missing} (found {schema.names})", path)
        return pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise AdmbenchError(f"not a readable Parquet file ({exc})", path) from exc


def _names(values: Iterable[object], limit: int = 5) -> str:
    vals = sorted(str(v) for v in values)
    more = f", ... ({len(vals)} in all)" if len(vals) > limit else ""
    return ", ".join(vals[:limit]) + more


def _type_problems(schema) -> list[str]:
    import pyarrow as pa

    def is_str(t) -> bool:
        return pa.types.is_string(t) or pa.types.is_large_string(t)

    def is_float_list(t) -> bool:
        return ((pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t))
                and pa.types.is_floating(t.value_type))

    wanted = {"scenario_id": (is_str, "string"), "track_id": (is_str, "string"),
              "probability": (pa.types.is_floating, "double"),
              "predicted_trajectory_x": (is_float_list, "list<double>"),
              "predicted_trajectory_y": (is_float_list, "list<double>")}
    return [f"column {name} is {schema.field(name).type}, expected {want}"
            for name, (ok, want) in wanted.items() if not ok(schema.field(name).type)]


@dataclass(frozen=True)
class _Rows:
    """A submission's rows as arrays (rows whose lists are not 60 long hold NaN)."""

    scenario: np.ndarray  # [R] object (str)
    track: np.ndarray  # [R] object (str)
    probability: np.ndarray  # [R] float64
    xy: np.ndarray  # [R, 60, 2] float64


def _list_values(column, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """(values [R, horizon] float64 with NaN where the list is not ``horizon`` long or null, lengths [R])."""
    import pyarrow as pa
    import pyarrow.compute as pc

    col = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    lengths = pc.fill_null(pc.list_value_length(col), -1).to_numpy(zero_copy_only=False).astype(np.int64)
    out = np.full((len(col), horizon), np.nan)
    ok = lengths == horizon
    if ok.any():
        kept = col.filter(pa.array(ok))
        flat = pc.list_flatten(kept).to_numpy(zero_copy_only=False).astype(np.float64)
        out[ok] = flat.reshape(-1, horizon)
    return out, lengths


def _inspect(table) -> tuple[list[str], _Rows | None]:
    """Schema-level and row-level problems, and the rows when the schema allows reading them."""
    problems: list[str] = []
    names = table.schema.names
    missing = [c for c in SUBMISSION_COLUMNS if c not in names]
    if missing:
        return [f"missing columns {missing} (the official columns are {list(SUBMISSION_COLUMNS)})"], None
    extra = [c for c in names if c not in SUBMISSION_COLUMNS]
    if extra:
        problems.append(f"extra columns {extra} (not in the official schema {list(SUBMISSION_COLUMNS)})")
    types = _type_problems(table.schema)
    if types:
        return problems + types, None
    if table.num_rows == 0:
        return [*problems, "no rows"], None
    nulls = {c: table.column(c).null_count for c in SUBMISSION_COLUMNS if table.column(c).null_count}
    if nulls:
        problems.append(f"null values: {nulls}")
    x, len_x = _list_values(table.column("predicted_trajectory_x"), HORIZON)
    y, len_y = _list_values(table.column("predicted_trajectory_y"), HORIZON)
    scenario = np.asarray(table.column("scenario_id").to_pylist(), dtype=object)
    track = np.asarray(table.column("track_id").to_pylist(), dtype=object)
    prob = table.column("probability").to_numpy().astype(np.float64)  # nulls become NaN
    bad_len = (len_x != HORIZON) | (len_y != HORIZON)
    if bad_len.any():
        found = sorted((set(len_x[bad_len].tolist()) | set(len_y[bad_len].tolist())) - {HORIZON})
        problems.append(f"{int(bad_len.sum())} rows whose trajectories are not {HORIZON} steps (lengths "
                        f"{found}; -1 = null) in scenarios {_names(set(scenario[bad_len]))}")
    prob_null = table.column("probability").is_null().to_numpy(zero_copy_only=False).astype(bool)
    nonfinite = (~bad_len & ~(np.isfinite(x).all(axis=1) & np.isfinite(y).all(axis=1))) | (
        ~np.isfinite(prob) & ~prob_null)
    if nonfinite.any():
        problems.append(f"{int(nonfinite.sum())} rows hold NaN or infinite values, in scenarios "
                        f"{_names(set(scenario[nonfinite]))}")
    out_of_range = (prob < 0) | (prob > 1)
    if out_of_range.any():
        problems.append(f"probabilities outside [0, 1] (av2's brier metrics raise on them) in scenarios "
                        f"{_names(set(scenario[out_of_range]))}")
    return problems, _Rows(scenario, track, prob, np.stack([x, y], axis=-1))


def _group_problems(rows: _Rows, num_modes: int) -> tuple[list[str], list[str]]:
    """(problems, K=1 ties) over the (scenario, track) groups, vectorised with polars."""
    import polars as pl

    # a 64-bit hash per trajectory, so that equal trajectories compare as integers (4x faster than
    # np.unique over rows; a collision among a test set's 150,000 rows has odds near 1e-9)
    traj = pl.Series(rows.xy.reshape(len(rows.probability), -1)).hash()
    df = pl.DataFrame({
        "scenario_id": rows.scenario.astype(str), "track_id": rows.track.astype(str),
        "probability": rows.probability, "traj": traj,
    })
    problems: list[str] = []
    # a row written twice; identical modes with equal probabilities inside K rows are a legal (degenerate)
    # forecast, so only repeats in tracks with more than K rows count
    over_k = df.select(pl.len().over("scenario_id", "track_id") > num_modes).to_series()
    dup = df.is_duplicated() & over_k
    if dup.any():
        problems.append(f"{int(dup.sum())} duplicate rows (same scenario, track, probability and trajectory) "
                        f"in scenarios {_names(set(df.filter(dup)['scenario_id']))}")
    tracks = df.group_by("scenario_id", "track_id", maintain_order=True).agg(
        n=pl.len(), total=pl.col("probability").sum(),
        probs=pl.col("probability").round(12).sort(descending=True),
    )
    wrong_k = tracks.filter(pl.col("n") != num_modes)
    if wrong_k.height:
        counts = sorted(set(wrong_k["n"].to_list()))
        problems.append(f"{wrong_k.height} tracks without exactly {num_modes} rows (found {counts}) in "
                        f"scenarios {_names(set(wrong_k['scenario_id']))}")
    total = tracks["total"].to_numpy()
    off = ~(np.abs(total - 1.0) <= ISCLOSE_ATOL + ISCLOSE_RTOL * np.abs(total))
    if off.any():
        problems.append(f"{int(off.sum())} tracks whose probabilities do not sum to 1 (av2 refuses them) in "
                        f"scenarios {_names(set(tracks.filter(pl.Series(off))['scenario_id']))}")
    differing = tracks.group_by("scenario_id").agg(pl.col("probs").n_unique().alias("u")).filter(pl.col("u") > 1)
    if differing.height:
        problems.append(f"{differing.height} scenarios whose tracks carry different probabilities (av2 keeps one "
                        f"vector per scenario, the last track's): {_names(differing['scenario_id'])}")
    top = df.filter(pl.col("probability") == pl.col("probability").max().over("scenario_id", "track_id"))
    tied = top.group_by("scenario_id", "track_id").agg(pl.col("traj").n_unique().alias("u")).filter(pl.col("u") > 1)
    ties = []
    if tied.height:
        ties.append(f"K=1 undefined for {tied.height} tracks: different trajectories share the top probability "
                    f"(the official reader's sort is not stable; admbench takes the first in file order) in "
                    f"scenarios {_names(set(tied['scenario_id']))}")
    return problems, ties


def _keys(scenario: np.ndarray, track: np.ndarray) -> np.ndarray:
    """``scenario/track`` strings, the join key of submissions and annotations."""
    return np.char.add(np.char.add(scenario.astype(str), "/"), track.astype(str))


def _coverage_problems(rows: _Rows, expected: Mapping[str, Collection[str]]) -> list[str]:
    have = set(np.unique(rows.scenario.astype(str)).tolist())
    have_tracks = set(np.unique(_keys(rows.scenario, rows.track)).tolist())
    problems = []
    missing = [s for s in expected if s not in have]
    if missing:
        problems.append(f"{len(missing)} expected scenarios missing: {_names(missing)}")
    lacking = [f"{s}/{t}" for s, ts in expected.items() if s in have for t in ts if f"{s}/{t}" not in have_tracks]
    if lacking:
        problems.append(f"{len(lacking)} scored tracks missing (scenario/track): {_names(lacking)}")
    unexpected = [s for s in have if s not in expected]
    if unexpected:
        problems.append(f"{len(unexpected)} unexpected scenarios (not among those expected): {_names(unexpected)}")
    return problems


def _all_problems(path: Path, expected: Mapping[str, Collection[str]] | None, num_modes: int
                  ) -> tuple[list[str], list[str], _Rows | None]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        return ["no such file"], [], None
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        return [f"not a readable Parquet file ({exc})"], [], None
    problems, rows = _inspect(table)
    if rows is None:
        return problems, [], None
    group, ties = _group_problems(rows, num_modes)
    problems += group
    if expected is not None:
        problems += _coverage_problems(rows, expected)
    return problems, ties, rows


def validate_submission_parquet(
    path: str | Path,
    expected: Mapping[str, Collection[str]] | None = None,
    num_modes: int = NUM_MODES,
) -> list[str]:
    """Every problem with a challenge Parquet file, one message per kind (empty list: the file is good).

    ``expected`` maps each scenario id to the track ids that must be predicted (the focal tracks of
    :func:`read_annotations`; None skips coverage). The kinds checked are :data:`PROBLEM_KINDS`."""
    problems, ties, _ = _all_problems(Path(path), expected, num_modes)
    return problems + ties


@dataclass(frozen=True)
class Annotations:
    """The released test annotations: one row per annotated track."""

    scenario_id: np.ndarray  # [N] str
    track_id: np.ndarray  # [N] str
    is_focal: np.ndarray  # [N] bool
    gt: np.ndarray  # [N, 60, 2] float64 city frame

    def focal(self) -> dict[str, set[str]]:
        """``{scenario_id: {focal track id}}``: what a single-agent submission must predict."""
        return {str(s): {str(t)} for s, t in zip(self.scenario_id[self.is_focal], self.track_id[self.is_focal])}


def read_annotations(path: str | Path) -> Annotations:
    """Read the released annotation Parquet (``ANNOTATION_COLUMNS``; other columns are ignored);
    AdmbenchError naming the file for anything the scorer could not use."""
    import pyarrow.compute as pc
    import pyarrow.types as pat

    path = Path(path)
    table = _read_table(path, ANNOTATION_COLUMNS, "annotation file")
    if table.num_rows == 0:
        raise AdmbenchError("no annotated tracks", path)
    for name in ANNOTATION_COLUMNS:
        if table.column(name).null_count:
            raise AdmbenchError(f"column {name} has null values", path)
    if not pat.is_boolean(table.schema.field("is_focal_track").type):
        raise AdmbenchError(f"column is_focal_track is {table.schema.field('is_focal_track').type}, expected bool",
                            path)
    for name in ("gt_trajectory_x", "gt_trajectory_y"):
        t = table.schema.field(name).type
        if not (pat.is_list(t) or pat.is_large_list(t) or pat.is_fixed_size_list(t)) or not (
                pat.is_floating(t.value_type) or pat.is_integer(t.value_type)):
            raise AdmbenchError(f"column {name} is {t}, expected list<double>", path)
    x, len_x = _list_values(table.column("gt_trajectory_x"), HORIZON)
    y, len_y = _list_values(table.column("gt_trajectory_y"), HORIZON)
    sid = np.asarray(pc.cast(table.column("scenario_id"), "string").to_pylist(), dtype=object)
    tid = np.asarray(pc.cast(table.column("track_id"), "string").to_pylist(), dtype=object)
    focal = table.column("is_focal_track").to_numpy(zero_copy_only=False).astype(bool)
    bad = (len_x != HORIZON) | (len_y != HORIZON) | ~np.isfinite(x).all(axis=1) | ~np.isfinite(y).all(axis=1)
    if np.any(bad & focal):
        raise AdmbenchError(f"focal ground truth not {HORIZON} finite positions in scenarios "
                            f"{_names(set(sid[bad & focal]))}", path)
    uniq, counts = np.unique(_keys(sid, tid), return_counts=True)
    if np.any(counts > 1):
        raise AdmbenchError(f"tracks annotated more than once: {_names(uniq[counts > 1])}", path)
    scen_all = np.unique(sid.astype(str))
    scen_focal, n_focal = np.unique(sid[focal].astype(str), return_counts=True)
    if len(scen_focal) != len(scen_all) or np.any(n_focal != 1):
        wrong = set(scen_all) - set(scen_focal[n_focal == 1])
        raise AdmbenchError(f"scenarios without exactly one focal track: {_names(wrong)}", path)
    return Annotations(sid, tid, focal, np.stack([x, y], axis=-1))


def score_submission_parquet(
    path: str | Path,
    annotations: Annotations | str | Path,
    num_modes: int = NUM_MODES,
) -> tuple[dict[str, float], list[str]]:
    """Score a challenge file on the focal tracks of ``annotations`` as the challenge script does:
    ``({column: unrounded value}, notes)`` with the leaderboard columns of
    admbench.metrics.argoverse2 (plus QCNet's minADE@FDE). Raises AdmbenchError listing the file's
    problems; the notes say where K=1 rests on a tie the official script breaks arbitrarily."""
    from admbench.metrics.argoverse2 import leaderboard_metrics

    path = Path(path)
    ann = annotations if isinstance(annotations, Annotations) else read_annotations(annotations)
    problems, ties, rows = _all_problems(path, ann.focal(), num_modes)
    if problems or rows is None:
        raise AdmbenchError("invalid submission: " + "; ".join(problems), path)
    # the focal rows of each annotated scenario, in annotation order, each track's rows in file order
    sel = ann.is_focal
    key_ann = _keys(ann.scenario_id[sel], ann.track_id[sel])  # unique (read_annotations checks)
    key_rows = _keys(rows.scenario, rows.track)
    by_key = np.argsort(key_ann)
    at = np.minimum(np.searchsorted(key_ann[by_key], key_rows), len(key_ann) - 1)
    which = np.where(key_ann[by_key][at] == key_rows, by_key[at], -1)  # annotation index of each row, or -1
    keep = np.flatnonzero(which >= 0)
    order = keep[np.argsort(which[keep], kind="stable")]
    s = len(key_ann)
    forecasts = rows.xy[order].reshape(s, num_modes, HORIZON, 2)
    probs = rows.probability[order].reshape(s, num_modes)
    return leaderboard_metrics(forecasts, ann.gt[sel], probs), ties
