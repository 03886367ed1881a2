"""Read one Argoverse 2 motion-forecasting scenario Parquet into dense arrays, strictly.

The official file (``scenario_<id>.parquet``) holds one row per observed (track, timestep) with
16 columns (:data:`COLUMNS`); files the ``av2`` package itself wrote with fastparquet carry two
more, ``map_id`` and ``slice_id`` (its test fixture does), which are read when present
(:data:`OPTIONAL_COLUMNS`). Anything else -- a missing or unknown column, a wrong Arrow type, a
null, a track whose type or category changes, two rows for one (track, timestep), an unknown
object type or city, a scenario id that differs from the file name, no focal track, a focal
track with no row in the observed window (or, in the test split, none at the last observed step) --
is an :class:`~admbench.errors.AdmbenchError` naming the file. A focal track that misses other steps
is read with those steps marked not valid (``valid``), as every other track; docs/readers.md says
how the framing, the losses and the metrics treat them.

The result equals ``av2.datasets.motion_forecasting.scenario_serialization.
load_argoverse_scenario_parquet`` field for field (tests/test_av2_reader.py): the same track
states, types, categories, headings, velocities and ``observed`` flags, and the same
``timestamps_ns`` (``np.linspace(start, end, num_timestamps)``, 110 values even for a test file,
which holds only the 50 observed steps). Tracks are ordered as HiVT orders actors (first
appearance among the observed rows, then future-only tracks), not as ``av2`` does (sorted by
id); the test compares them by id.

Everything is columnar (pyarrow -> numpy); there is no per-row Python.
"""

from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NoReturn

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from admbench.core.arrow_buffer import arrow_memory
from admbench.core.files import read_capped
from admbench.errors import AdmbenchError
from admbench.scene.contract import TRACK_CATEGORIES
from admbench.scene.limits import MAX_CITY_COORD, MAX_HEADING, MAX_SPEED, MAX_STEP_JUMP, MAX_TRACKS, max_rows
from admbench.scene.raw import RawScene
from admbench.scene.spec import ARGOVERSE2

# column -> Arrow type, in the official files' order
COLUMNS: dict[str, pa.DataType] = {
    "observed": pa.bool_(),
    "track_id": pa.string(),
    "object_type": pa.string(),
    "object_category": pa.int64(),
    "timestep": pa.int64(),
    "position_x": pa.float64(),
    "position_y": pa.float64(),
    "heading": pa.float64(),
    "velocity_x": pa.float64(),
    "velocity_y": pa.float64(),
    "scenario_id": pa.string(),
    "start_timestamp": pa.float64(),
    "end_timestamp": pa.float64(),
    "num_timestamps": pa.int64(),
    "focal_track_id": pa.string(),
    "city": pa.string(),
}
OPTIONAL_COLUMNS: dict[str, pa.DataType] = {"map_id": pa.uint64(), "slice_id": pa.string()}
CITIES = ("austin", "dearborn", "miami", "palo-alto", "pittsburgh", "washington-dc")
AV_TRACK_ID = "AV"  # the ego vehicle's track id in every AV2 scenario
FOCAL = TRACK_CATEGORIES.index("focal")
SPLITS = ("train", "val", "test", "sample")
MAX_SCENARIO_BYTES = 64 << 20  # real scenario files hold 38-166 KB; a larger one is refused unread
# per-scenario string constants, read as Arrow dictionaries: a column whose dictionary holds one
# value is constant without a look at its rows, and the read skips building a string per row
# (read and constant checks ~0.2 ms a file cheaper, docs/convert.md)
_READ_AS_DICTIONARY = ("scenario_id", "focal_track_id", "city")
# per-scenario constants: every row must agree with the first
_CONSTANT = ("scenario_id", "start_timestamp", "end_timestamp", "num_timestamps", "focal_track_id", "city",
             "map_id", "slice_id")


@dataclass
class Av2Scenario:
    """One AV2 scenario as dense arrays (N tracks, T = the steps the file has rows for: 110, or 50 for
    test). Tracks ``[0, num_observed)`` have a row in the observed window, in first-appearance order."""

    scenario_id: str
    city: str
    split: str
    source: str  # the Parquet path
    timestamps_ns: np.ndarray  # float64 [num_timestamps], as av2: linspace(start, end, num_timestamps)
    track_ids: list[str]  # [N]
    object_types: np.ndarray  # int8 [N], index into ARGOVERSE2.object_types
    categories: np.ndarray  # int8 [N], index into TRACK_CATEGORIES
    positions: np.ndarray  # float64 [N, T, 2], city frame, 0 where not valid
    headings: np.ndarray  # float64 [N, T], radians, 0 where not valid
    velocities: np.ndarray  # float64 [N, T, 2], m/s, 0 where not valid
    observed: np.ndarray  # bool [N, T], the file's ``observed`` flag (False where not valid)
    valid: np.ndarray  # bool [N, T], a row exists for (track, step)
    focal_index: int
    av_index: int
    num_observed: int
    map_id: int | None = None
    slice_id: str | None = None

    @property
    def num_tracks(self) -> int:
        return len(self.track_ids)

    @property
    def scored(self) -> np.ndarray:
        """bool [N]: tracks scored in the multi-agent challenge (scored and focal)."""
        return self.categories >= TRACK_CATEGORIES.index("scored")


def scenario_id_from_name(path: str | Path) -> str:
    """``.../scenario_<id>.parquet`` -> ``<id>``; any other name is a user error."""
    name = Path(path).name
    if not (name.startswith("scenario_") and name.endswith(".parquet")) or len(name) <= 17:
        raise AdmbenchError("not an AV2 scenario file name (expected scenario_<id>.parquet)", path)
    return name[len("scenario_"):-len(".parquet")]


def read_av2_scenario(path: str | Path, *, split: str = "train") -> Av2Scenario:
    """Read and check ``scenario_<id>.parquet`` (see the module docstring). ``split`` is one of
    train, val, sample (all 110 steps) or test (the 50 observed steps only)."""
    name = str(path)
    if split not in SPLITS:
        raise AdmbenchError(f"unknown split {split!r} (expected one of {', '.join(SPLITS)})", name)
    file_id = scenario_id_from_name(path)
    try:
        # the file's bytes in one read, parsed from memory (cheaper than pyarrow's own file handle
        # for these ~60 KB files, docs/convert.md), in Arrow-owned memory (core/arrow_buffer); no
        # dataset machinery, and no thread pool (one small file: it costs more than it saves)
        # (never through a symbolic link: the file must be the folder's own)
        data = read_capped(path, MAX_SCENARIO_BYTES, "an AV2 scenario file", name=name, follow_links=False,
                           missing="scenario file not found")
        source = pa.BufferReader(arrow_memory(data))
        try:
            parquet = pq.ParquetFile(source, read_dictionary=_READ_AS_DICTIONARY)
        except KeyError:  # one of them is missing: the schema check of the plain read names it
            parquet = pq.ParquetFile(source)
        rows, most = parquet.metadata.num_rows, max_rows(ARGOVERSE2.num_steps)
        if rows > most:  # from the footer, before a column is decoded
            raise AdmbenchError(f"{rows} rows, more than a scenario holds ({most}: {MAX_TRACKS} tracks x "
                                f"{ARGOVERSE2.num_steps} timesteps)", name)
        table = parquet.read(use_threads=False)
    except (OSError, pa.ArrowException) as exc:
        raise AdmbenchError(f"not a readable Parquet file ({exc})", name) from None
    return _Checker(table, name).scenario(split, file_id)


@lru_cache(maxsize=16)
def _value_set(vocabulary: tuple[str, ...], type_: pa.DataType) -> pa.Array:
    return pa.array(vocabulary, type_)


def _all_equal(arr: pa.Array) -> bool:
    """Whether every value of a null-free array equals the first, in numpy (a per-scenario column:
    cheaper than an Arrow kernel call per column); False only means "check row by row"."""
    if pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type):
        width = np.int64 if pa.types.is_large_string(arr.type) else np.int32
        offsets = np.frombuffer(arr.buffers()[1], dtype=width)[arr.offset : arr.offset + len(arr) + 1]
        lengths = np.diff(offsets)
        if (lengths != lengths[0]).any():
            return False
        data = np.frombuffer(arr.buffers()[2], dtype=np.uint8)[offsets[0] : offsets[-1]]
        rows = data.reshape(len(arr), int(lengths[0]))
        return bool((rows == rows[:1]).all())
    values = arr.to_numpy(zero_copy_only=False)
    return bool((values == values[:1]).all())


class _Checker:
    """One file's table and the helpers that turn each defect into one line naming the file."""

    def __init__(self, table: pa.Table, name: str) -> None:
        self.name = name
        self.table = table
        self._schema(table.schema)
        if table.num_rows == 0:
            self.fail("no rows")

    def fail(self, message: str) -> NoReturn:
        raise AdmbenchError(message, self.name)

    def _schema(self, schema: pa.Schema) -> None:
        names = schema.names
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            self.fail(f"repeated column(s) {', '.join(repeated)}")
        missing = [c for c in COLUMNS if c not in names]
        extra = [n for n in names if n not in COLUMNS and n not in OPTIONAL_COLUMNS]
        if missing or extra:
            parts = ([f"missing column(s) {', '.join(missing)}"] if missing else []) + (
                [f"unexpected column(s) {', '.join(extra)}"] if extra else [])
            self.fail(f"bad columns ({'; '.join(parts)}); expected the 16 AV2 scenario columns")
        for col, want in {**COLUMNS, **OPTIONAL_COLUMNS}.items():
            if col not in names:
                continue
            stored = got = schema.field(col).type
            if pa.types.is_dictionary(got) and want == pa.string():  # read so, or pandas categoricals
                got = got.value_type
            ok = got == want or (want == pa.string() and got == pa.large_string())
            if not ok:
                self.fail(f"column {col} has type {stored}, expected {want}")

    def column(self, col: str, decode: bool = True) -> pa.Array:
        """The null-free column; a dictionary one decoded to its values unless ``decode`` is False."""
        chunks = self.table.column(col)
        arr = chunks.chunk(0) if chunks.num_chunks == 1 else chunks.combine_chunks()
        if arr.null_count:
            row = int(np.flatnonzero(arr.is_null().to_numpy(zero_copy_only=False))[0])
            self.fail(f"row {row}: column {col} is null")
        return arr.dictionary_decode() if decode and pa.types.is_dictionary(arr.type) else arr

    def numbers(self, col: str) -> np.ndarray:
        values = self.column(col).to_numpy(zero_copy_only=False)
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            row = int(np.flatnonzero(~np.isfinite(values))[0])
            self.fail(f"row {row}: column {col} is {values[row]} (not finite)")
        return values

    def bounded(self, col: str, bound: float, unit: str, values: np.ndarray | None = None) -> np.ndarray:
        """A float column whose every value is finite and at most ``bound`` in magnitude (``values``:
        the column, or a quantity derived from it row by row, as a speed from two velocity columns)."""
        values = self.numbers(col) if values is None else values
        absurd = np.abs(values) > bound
        if absurd.any():
            row = int(np.flatnonzero(absurd)[0])
            self.fail(f"row {row}: {col} {float(values[row])!r} is beyond the physical bound "
                      f"(|{col.split()[0]}| <= {bound:g} {unit})")
        return values

    def constant(self, col: str) -> object:
        """The one value a per-scenario column holds (every row must agree)."""
        arr = self.column(col, decode=False)
        if pa.types.is_dictionary(arr.type):
            if len(arr.dictionary) == 1:  # every (non-null) row holds that one value
                return arr.dictionary[0].as_py()
            arr = arr.dictionary_decode()
        first = arr[0]
        if _all_equal(arr):
            return first.as_py()
        differs = pc.not_equal(arr, first).to_numpy(zero_copy_only=False)
        if differs.any():
            row = int(np.flatnonzero(differs)[0])
            self.fail(f"column {col} is not constant: row 0 says {first.as_py()!r}, row {row} says {arr[row].as_py()!r}")
        return first.as_py()

    def codes(self, col: str, vocabulary: tuple[str, ...]) -> np.ndarray:
        """Each row's index into ``vocabulary``; an unknown word is a user error."""
        arr = self.column(col)
        index = pc.index_in(arr, value_set=_value_set(vocabulary, arr.type)).to_numpy(zero_copy_only=False)
        unknown = np.isnan(index) if index.dtype.kind == "f" else index < 0
        if unknown.any():
            row = int(np.flatnonzero(unknown)[0])
            self.fail(f"row {row}: unknown {col} {arr[row].as_py()!r} (expected one of {', '.join(vocabulary)})")
        return index.astype(np.int8)

    def _check_jumps(self, positions: np.ndarray, valid: np.ndarray, cell: np.ndarray, ids: list[str],
                     width: int) -> None:
        """No track moves more than :data:`MAX_STEP_JUMP` between two consecutive timesteps."""
        d = np.diff(positions, axis=1)
        squared = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
        both = valid[:, 1:] & valid[:, :-1]
        if squared[both].max(initial=0.0) > MAX_STEP_JUMP**2:
            actor, t = (int(i) for i in np.argwhere(both & (squared > MAX_STEP_JUMP**2))[0])
            row = int(np.flatnonzero(cell == actor * width + t + 1)[0])
            self.fail(f"row {row}: track {ids[actor]} moves {squared[actor, t] ** 0.5:.1f} m in one timestep "
                      f"(at most {MAX_STEP_JUMP:g} m: not a physical motion)")

    def per_track(self, col: str, values: np.ndarray, actor: np.ndarray, k: int,
                  ids: list[str]) -> np.ndarray:
        """One value per track from a per-row column that must not change along a track."""
        out = np.empty(k, dtype=values.dtype)
        out[actor] = values
        changed = out[actor] != values
        if changed.any():
            row = int(np.flatnonzero(changed)[0])
            self.fail(f"row {row}: track {ids[actor[row]]} changes {col}")
        return out

    def scenario(self, split: str, file_id: str) -> Av2Scenario:
        meta = {c: self.constant(c) for c in _CONSTANT if c in self.table.column_names}
        if meta["scenario_id"] != file_id:
            self.fail(f"scenario_id {meta['scenario_id']!r} does not match the file name ({file_id!r})")
        if meta["city"] not in CITIES:
            self.fail(f"unknown city {meta['city']!r} (AV2 cities: {', '.join(CITIES)})")
        num_ts = int(meta["num_timestamps"])
        if num_ts != ARGOVERSE2.num_steps:
            self.fail(f"num_timestamps is {num_ts}, AV2 scenarios have {ARGOVERSE2.num_steps}")
        start, end = float(meta["start_timestamp"]), float(meta["end_timestamp"])
        if not (np.isfinite(start) and np.isfinite(end) and end > start):
            self.fail(f"start_timestamp {start!r} / end_timestamp {end!r} are not increasing")

        width = ARGOVERSE2.num_history if split == "test" else ARGOVERSE2.num_steps
        step = self.numbers("timestep")
        bad = (step < 0) | (step >= width)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            self.fail(f"row {row}: timestep {int(step[row])} outside [0, {width}) for split {split}")

        # tracks: dictionary codes in first-appearance order; HiVT's order puts observed ones first
        encoded = pc.dictionary_encode(self.column("track_id"))
        codes = encoded.indices.to_numpy(zero_copy_only=False).astype(np.int64)
        ids_all = encoded.dictionary.to_pylist()
        k, n_rows = len(ids_all), len(codes)
        if k > MAX_TRACKS:  # before the per-(track, step) arrays, which grow as k x 110
            self.fail(f"{k} tracks, more than a scenario holds ({MAX_TRACKS})")
        rows = np.arange(n_rows)
        observed_window = step < ARGOVERSE2.num_history
        first_obs = np.full(k, 2 * n_rows, dtype=np.int64)
        np.minimum.at(first_obs, codes[observed_window], rows[observed_window])
        first_any = np.full(k, n_rows, dtype=np.int64)
        np.minimum.at(first_any, codes, rows)
        num_observed = int((first_obs < n_rows).sum())
        order = np.argsort(np.minimum(first_obs, first_any + n_rows), kind="stable")
        rank = np.empty(k, dtype=np.int64)
        rank[order] = np.arange(k)
        actor = rank[codes]
        ids = [ids_all[i] for i in order.tolist()]

        cell = actor * width + step
        counts = np.bincount(cell, minlength=k * width)
        if counts.max() > 1:
            row = int(np.flatnonzero(counts[cell] > 1)[0])
            self.fail(f"row {row}: track {ids[actor[row]]} has two rows at timestep {int(step[row])}")
        valid = counts.astype(bool).reshape(k, width)

        def dense(values: np.ndarray, fill=0.0) -> np.ndarray:
            out = np.full(k * width, fill, dtype=values.dtype)
            out[cell] = values
            return out.reshape(k, width)

        px, py = (self.bounded(c, MAX_CITY_COORD, "m") for c in ("position_x", "position_y"))
        vx, vy = self.numbers("velocity_x"), self.numbers("velocity_y")
        self.bounded("speed (velocity_x, velocity_y)", MAX_SPEED, "m/s", np.hypot(vx, vy))
        positions = np.stack([dense(px), dense(py)], axis=-1)
        velocities = np.stack([dense(vx), dense(vy)], axis=-1)
        headings = dense(self.bounded("heading", MAX_HEADING, "rad"))
        self._check_jumps(positions, valid, cell, ids, width)
        observed = dense(self.numbers("observed"), False)

        object_types = self.per_track("object_type", self.codes("object_type", ARGOVERSE2.object_types), actor, k, ids)
        category = self.numbers("object_category")
        bad = (category < 0) | (category >= len(TRACK_CATEGORIES))
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            self.fail(f"row {row}: object_category {int(category[row])} outside 0..3")
        categories = self.per_track("object_category", category.astype(np.int8), actor, k, ids)

        focal = np.flatnonzero(categories == FOCAL)
        if focal.size != 1:
            self.fail(f"{'no' if focal.size == 0 else focal.size} focal track(s) (object_category 3); expected one")
        focal_index = int(focal[0])
        if ids[focal_index] != meta["focal_track_id"]:
            self.fail(f"focal_track_id {meta['focal_track_id']!r} does not match the focal track {ids[focal_index]!r}")
        now = ARGOVERSE2.now
        # a focal track with gaps is kept, its missing steps masked (docs/readers.md, "Focal tracks with
        # gaps"); one without any observed row has no history to forecast from, and a test focal track
        # without a row at `now` has no position to forecast from
        if not valid[focal_index, :ARGOVERSE2.num_history].any():
            self.fail(f"focal track {ids[focal_index]} has no row in the observed window (timesteps 0-{now})")
        if split == "test" and not valid[focal_index, now]:
            self.fail(f"focal track {ids[focal_index]} has no row at timestep {now} (the last observed step), "
                      "which a test forecast starts from")
        if AV_TRACK_ID not in ids:
            self.fail(f"no {AV_TRACK_ID} track (the ego vehicle)")
        av_index = ids.index(AV_TRACK_ID)
        if not valid[av_index, now - 1 : now + 1].all():
            self.fail(f"the {AV_TRACK_ID} track has no row at timestep {now - 1} or {now}, needed for the scene frame")

        return Av2Scenario(
            scenario_id=file_id,
            city=str(meta["city"]),
            split=split,
            source=self.name,
            timestamps_ns=np.linspace(start, end, num=num_ts),
            track_ids=ids,
            object_types=object_types,
            categories=categories,
            positions=positions,
            headings=headings,
            velocities=velocities,
            observed=observed,
            valid=valid,
            focal_index=focal_index,
            av_index=av_index,
            num_observed=num_observed,
            map_id=None if meta.get("map_id") is None else int(meta["map_id"]),
            slice_id=meta.get("slice_id"),
        )


def seq_id_of(scenario_id: str) -> int:
    """The int64 ``seq_id`` shards index an AV2 scenario by: the first 60 bits of its UUID (so the id
    is readable back as the UUID's first 15 hex digits), or of a BLAKE2b digest for a non-UUID id.
    The full UUID is kept beside it (``Scene.scenario_id``)."""
    try:
        return uuid.UUID(scenario_id).int >> 68
    except ValueError:
        return int.from_bytes(hashlib.blake2b(scenario_id.encode(), digest_size=8).digest(), "big") >> 4


def to_raw_scene(s: Av2Scenario) -> RawScene:
    """The dataset-neutral raw scene the HiVT framing reads (focal track as the scored agent,
    ``AV`` as the frame's AV); headings and velocities stay in the Av2Scenario."""
    steps = s.positions.shape[1]
    return RawScene(
        seq_id=seq_id_of(s.scenario_id),
        city=s.city,
        source=s.source,
        timestamps=s.timestamps_ns[:steps] * 1e-9,  # seconds, as AV1's TIMESTAMP (Scene.timestamps)
        track_ids=list(s.track_ids),
        object_types=s.object_types,
        positions=s.positions,
        valid=s.valid,
        av_index=s.av_index,
        agent_index=s.focal_index,
        num_observed=s.num_observed,
        rows_at_now=None,  # actors present at step 49, in track order
        dataset=ARGOVERSE2.name,
        categories=s.categories,
        scenario_id=s.scenario_id,
    )
