"""The Arrow schema of a scene row, and exact conversions Scene <-> Arrow (one row per scene).

``SCHEMA`` is the one definition (of an Argoverse 1 shard; :func:`schema_for` derives the one of
another dataset); every Parquet shard carries its schema version and the admbench version in its
file metadata, and readers refuse any other version.

Datasets. The time axis comes from the scenes' :class:`~admbench.scene.spec.DatasetSpec`: an
Argoverse 2 shard (``schema_for(ARGOVERSE2)``) has 110-step ``positions`` / ``padding_mask`` and
50-step ``bos_mask`` (shapes in the field metadata), two more columns (``categories``: the AV2
track category of each actor; ``scenario_id``: the scenario's UUID) and the file metadata
``admbench.dataset = argoverse2`` with schema version :data:`AV2_SCHEMA_VERSION` (5). Argoverse 1
shards are unchanged, byte for byte: version 4, no dataset key (absent means argoverse1). A reader
derives the dataset from the file and refuses a version that does not belong to it, so an older
admbench refuses an AV2 shard with the usual "convert again" line instead of misreading it.

Stored vs reconstructed. Three Scene fields are *not* stored, because they are pure float32
functions of stored fields and are rebuilt bit for bit by the same code that built them:

* ``x``, ``y``  = :func:`admbench.scene.frames.local_frames` of ``positions`` and
  ``padding_mask`` (HiVT's rewrite: ``x[t] = p[t] - p[t-1]``, ``y[t] = p[t] - p[now]``, 0 where
  padded; ``now`` = 19 for AV1, 49 for AV2);
* ``lane_actor_vectors[e] = lane_positions[lane] - positions[actor, now]`` (HiVT subtracts the same
  two float32 values), for the pairs ``lane_actor_index`` (``lane_actor_lane``, ``lane_actor_actor``).

and ``lane_vectors`` is stored only where it is not implied: HiVT's vector of segment i is
``c[i+1] - c[i]`` of the framed centerline, and ``c[i+1]`` is the next segment's start inside a
lane, so the ``implicit`` bit of ``lane_flags[i]`` (checked bitwise by the writer) says
``lane_vectors[i] == lane_positions[i+1] - lane_positions[i]``; the others (each lane's last
segment) are in ``lane_vector_rest``. Together this keeps shards under half the CSV bytes even for
the 20-step test split, whose map part is as large as a full scene's. ``y`` is absent
(``has_future`` false) for test scenes.

Two layouts trade Arrow nesting for read speed, because Parquet decodes repetition/definition
levels for every value of a list column (~40 ns per value here):

* the per-segment lane attributes are one ``lane_flags`` uint8 list (bit 0 is_intersection, bits
  1-2 turn direction, bit 3 traffic control, bit 4 implicit vector) instead of four lists;
* the E ~ 4,000 lane-actor pairs per scene are two ``binary`` values per scene holding
  little-endian uint16 arrays (no per-value levels): ``lane_actor_lane`` the sorted lane indices
  as differences (the first absolute), ``lane_actor_actor`` the actor indices. On a real train
  shard this read 7x faster than ``list<int32>``/``list<int16>`` and is 26% smaller.

Both are widened to Scene's dtypes on read. Scenes with >= 65,536 lane segments or actors are
refused by the writer.

Layout. Every per-scene array is one flat list column in row-major (C) order; its shape is in the
field's metadata (``shape``, e.g. ``N,50,2``) and is checked against the other columns on read.
Fixed-size list nesting (``list<fixed<fixed<float32,2>,50>>``) was measured and dropped: Parquet
has no fixed-size lists, so each nesting level becomes repetition/definition levels decoded per
value, and reading a real train shard was ~1.6x slower than with flat lists of the same bytes.

:func:`decode_table` turns a table into flat numpy columns with offsets (:class:`SceneColumns`),
vectorised over all rows; :func:`table_to_scenes` slices that into Scene objects and the shard
loader gathers batches from it without building per-scene objects.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from admbench import __version__
from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.scene.spec import ARGOVERSE1, SPECS, DatasetSpec, dataset_spec

SCHEMA_VERSION: int = 4  # Argoverse 1 shards (no dataset key)
AV2_SCHEMA_VERSION: int = 5  # the first version with a dataset key; Argoverse 2 shards


class _SchemaVersions(Mapping[str, int]):
    """The schema version of each known dataset's shards (``scene.spec.SPECS``, so a registered dataset
    is included): Argoverse 1's own, every other dataset the first version with a dataset key."""

    def __getitem__(self, name: str) -> int:
        if name not in SPECS:
            raise KeyError(name)
        return SCHEMA_VERSION if name == ARGOVERSE1.name else AV2_SCHEMA_VERSION

    def __iter__(self) -> Iterator[str]:
        return iter(SPECS)

    def __len__(self) -> int:
        return len(SPECS)


SCHEMA_VERSIONS: Mapping[str, int] = _SchemaVersions()
VERSION_KEY = b"admbench.schema_version"
ADMBENCH_VERSION_KEY = b"admbench.version"
DATASET_KEY = b"admbench.dataset"


def _xy(t: pa.DataType) -> pa.DataType:
    return pa.list_(t, 2)  # fixed-size list of 2


def _arr(name: str, t: pa.DataType, shape: str) -> pa.Field:
    """A per-scene array column: a flat list in C order, its shape in the field metadata."""
    return pa.field(name, pa.list_(t), nullable=False, metadata={b"shape": shape.encode()})


_COLUMNS: list[pa.Field] = [
    pa.field("seq_id", pa.int64(), nullable=False),
    pa.field("city", pa.string(), nullable=False),
    pa.field("split", pa.string(), nullable=False),
    pa.field("source", pa.string(), nullable=False),
    _arr("timestamps", pa.float64(), "T"),  # [T] seconds
    _arr("track_ids", pa.string(), "N"),  # [N]
    _arr("object_types", pa.int8(), "N"),  # [N]
    pa.field("av_index", pa.int32(), nullable=False),
    pa.field("agent_index", pa.int32(), nullable=False),
    _arr("valid", pa.bool_(), "N,T"),  # [N*T]
    _arr("city_positions", pa.float64(), "N,T,2"),
    pa.field("rows_at_19", pa.list_(pa.int32()), nullable=True, metadata={b"shape": b"K"}),  # or null
    pa.field("origin", _xy(pa.float64()), nullable=False),
    pa.field("theta", pa.float64(), nullable=False),
    _arr("positions", pa.float32(), "N,50,2"),
    _arr("padding_mask", pa.bool_(), "N,50"),
    _arr("bos_mask", pa.bool_(), "N,20"),
    _arr("rotate_angles", pa.float32(), "N"),  # [N]
    pa.field("has_future", pa.bool_(), nullable=False),  # y stored implicitly (reconstructed)
    _arr("lane_positions", pa.float32(), "L,2"),
    _arr("lane_flags", pa.uint8(), "L"),  # FLAG_* bits
    _arr("lane_vector_rest", pa.float32(), "L_rest,2"),  # lane_vectors where not FLAG_IMPLICIT
    pa.field("lane_actor_lane", pa.binary(), nullable=False,
             metadata={b"shape": b"E", b"dtype": b"<u2", b"coding": b"first value, then differences"}),
    pa.field("lane_actor_actor", pa.binary(), nullable=False, metadata={b"shape": b"E", b"dtype": b"<u2"}),
]

SCHEMA: pa.Schema = pa.schema(_COLUMNS).with_metadata(
    {VERSION_KEY: str(SCHEMA_VERSION).encode(), ADMBENCH_VERSION_KEY: __version__.encode()}
)
# columns an AV2 shard adds after the AV1 ones
_AV2_COLUMNS: list[pa.Field] = [
    _arr("categories", pa.int8(), "N"),  # [N] TrackCategory value per actor
    pa.field("scenario_id", pa.string(), nullable=False),
]


def _with_time_axis(field: pa.Field, spec: DatasetSpec) -> pa.Field:
    """The AV1 field with its shape metadata on ``spec``'s time axis (50 -> S, 20 -> H)."""
    shape = (field.metadata or {}).get(b"shape", b"").decode()
    dims = [str(spec.num_steps) if d == "50" else str(spec.num_history) if d == "20" else d
            for d in shape.split(",")]
    if not shape or dims == shape.split(","):
        return field
    return field.with_metadata({**field.metadata, b"shape": ",".join(dims).encode()})


def schema_for(spec: DatasetSpec | str) -> pa.Schema:
    """The scene schema of a dataset: ``SCHEMA`` itself for Argoverse 1 (unchanged), else the same
    columns on the dataset's time axis plus ``_AV2_COLUMNS``, with the dataset in the metadata."""
    spec = dataset_spec(spec) if isinstance(spec, str) else spec
    if spec.name == ARGOVERSE1.name:
        return SCHEMA
    schema = _SCHEMAS.get(spec)
    if schema is None:  # built once per dataset spec
        columns = [_with_time_axis(f, spec) for f in _COLUMNS] + _AV2_COLUMNS
        schema = _SCHEMAS[spec] = pa.schema(columns).with_metadata({
            VERSION_KEY: str(SCHEMA_VERSIONS[spec.name]).encode(), ADMBENCH_VERSION_KEY: __version__.encode(),
            DATASET_KEY: spec.name.encode()})
    return schema


_SCHEMAS: dict[DatasetSpec, pa.Schema] = {}


def schema_dataset(schema: pa.Schema) -> str:
    """The dataset a shard's schema says it holds (no key: argoverse1, as every version-4 shard)."""
    return (schema.metadata or {}).get(DATASET_KEY, ARGOVERSE1.name.encode()).decode(errors="replace")
# what SceneLoader reads: everything a Batch needs (no raw tracks, ids, timestamps)
BATCH_COLUMNS = ["seq_id", "city", "av_index", "agent_index", "origin", "theta", "positions", "padding_mask",
                 "bos_mask", "rotate_angles", "has_future", "lane_positions", "lane_flags",
                 "lane_vector_rest", "lane_actor_lane", "lane_actor_actor"]
FLAG_INTERSECTION, FLAG_TURN_SHIFT, FLAG_TRAFFIC_CONTROL, FLAG_IMPLICIT = 1, 1, 8, 16
FLOAT_COLUMNS = ["timestamps", "city_positions", "origin", "theta", "positions", "rotate_angles",
                 "lane_positions", "lane_vector_rest"]


def _offsets(counts: Sequence[int] | np.ndarray) -> np.ndarray:
    out = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=out[1:])
    return out


def _list(values: pa.Array, counts: np.ndarray) -> pa.Array:
    """A ListArray of len(counts) rows over ``values`` (int32 offsets: far below 2**31 per shard)."""
    offsets = _offsets(counts)
    if offsets[-1] >= 2**31:
        raise ValueError("too many values for one table; write smaller shards")
    return pa.ListArray.from_arrays(pa.array(offsets.astype(np.int32)), values)


def _fixed(values: np.ndarray, *widths: int) -> pa.Array:
    """Nest a flat numpy array into fixed-size lists, innermost width last."""
    arr: pa.Array = pa.array(np.ascontiguousarray(values).reshape(-1))
    for w in reversed(widths):
        arr = pa.FixedSizeListArray.from_arrays(arr, w)
    return arr


def _cat(arrays: list[np.ndarray], dtype, tail: tuple[int, ...] = ()) -> np.ndarray:
    if not arrays:
        return np.zeros((0, *tail), dtype=dtype)
    return np.concatenate([np.asarray(a, dtype=dtype).reshape(-1, *tail) for a in arrays], axis=0)


def implicit_vectors(lane_positions: np.ndarray, lane_vectors: np.ndarray) -> np.ndarray:
    """bool [L]: where a segment's vector is bitwise the next segment's start minus its own."""
    implied = np.zeros(len(lane_positions), dtype=bool)
    if len(lane_positions) > 1:
        nxt = lane_positions[1:] - lane_positions[:-1]
        implied[:-1] = (nxt.view(np.int32) == lane_vectors[:-1].view(np.int32)).all(axis=1)
    return implied


def _expand_vectors(lane_positions: np.ndarray, implicit: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Inverse of :func:`implicit_vectors` (the same float32 subtraction, so bitwise equal)."""
    vectors = np.empty_like(lane_positions)
    vectors[:-1] = lane_positions[1:] - lane_positions[:-1]
    vectors[np.flatnonzero(~implicit)] = rest
    return vectors


def _flags(scene: Scene, implicit: np.ndarray) -> np.ndarray:
    return (scene.is_intersections.astype(np.uint8) * FLAG_INTERSECTION
            | (scene.turn_directions.astype(np.uint8) << FLAG_TURN_SHIFT)
            | scene.traffic_controls.astype(np.uint8) * FLAG_TRAFFIC_CONTROL
            | implicit.astype(np.uint8) * FLAG_IMPLICIT)


def _u16_blobs(arrays: list[np.ndarray]) -> pa.Array:
    """One binary value per scene: the little-endian uint16 bytes of its array."""
    counts = np.array([len(a) for a in arrays], dtype=np.int64)
    data = _cat(arrays, np.int64)
    if data.size and (data.min() < 0 or data.max() >= 2**16):
        raise ValueError("pair index outside uint16")
    offsets = (2 * _offsets(counts)).astype(np.int32)
    return pa.Array.from_buffers(pa.binary(), len(arrays), [None, pa.py_buffer(offsets),
                                                             pa.py_buffer(data.astype("<u2").tobytes())])


def _u16_values(arr: pa.Array) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (in elements, from 0) and the concatenated uint16 values of a binary column."""
    raw = np.frombuffer(arr.buffers()[1], dtype=np.int32, count=len(arr) + 1 + arr.offset)[arr.offset:]
    off = raw.astype(np.int64)
    if ((off - off[0]) % 2).any():
        raise ValueError("a uint16 blob has an odd byte length")
    data = arr.buffers()[2]
    values = (np.frombuffer(data, dtype="<u2", count=int(off[-1] - off[0]) // 2, offset=int(off[0]))
              if data is not None and off[-1] > off[0] else np.zeros(0, dtype="<u2"))
    return (off - off[0]) // 2, values


def scenes_dataset(scenes: Sequence[Scene]) -> DatasetSpec:
    """The one dataset of ``scenes`` (a shard never mixes two; none: Argoverse 1)."""
    names = sorted({s.dataset for s in scenes})
    if len(names) > 1:
        raise AdmbenchError(f"one shard cannot hold scenes of several datasets ({', '.join(names)})")
    return dataset_spec(names[0]) if names else ARGOVERSE1


def scenes_to_table(scenes: Sequence[Scene]) -> pa.Table:
    """One row per scene, in the given order, conforming to ``schema_for`` their dataset (metadata
    included; Argoverse 1: ``SCHEMA``)."""
    spec = scenes_dataset(scenes)
    steps, hist = spec.num_steps, spec.num_history
    for s in scenes:
        s.validate()
        if s.num_actors >= 2**16 or s.num_lanes >= 2**16:
            raise AdmbenchError(f"scene {s.seq_id} ({s.source}): {s.num_actors} actors / {s.num_lanes} lane "
                                "segments exceed the uint16 pair index")
    n = np.array([s.num_actors for s in scenes], dtype=np.int64)
    nt = np.array([s.num_actors * len(s.timestamps) for s in scenes], dtype=np.int64)
    lanes = np.array([s.num_lanes for s in scenes], dtype=np.int64)
    implicit = [implicit_vectors(np.asarray(s.lane_positions, np.float32), np.asarray(s.lane_vectors, np.float32))
                for s in scenes]
    rest = [s.lane_vectors[~m] for s, m in zip(scenes, implicit)]
    rows19 = [s.rows_at_now for s in scenes]
    k19 = np.array([0 if r is None else len(r) for r in rows19], dtype=np.int64)
    rows19_arr = _list(pa.array(_cat([r for r in rows19 if r is not None], np.int32)), k19)
    if any(r is None for r in rows19):
        mask = pa.array([r is None for r in rows19])
        rows19_arr = pa.ListArray.from_arrays(rows19_arr.offsets, rows19_arr.values, mask=mask)
    cols = {
        "seq_id": pa.array([s.seq_id for s in scenes], pa.int64()),
        "city": pa.array([s.city for s in scenes], pa.string()),
        "split": pa.array([s.split for s in scenes], pa.string()),
        "source": pa.array([s.source for s in scenes], pa.string()),
        "timestamps": _list(pa.array(_cat([s.timestamps for s in scenes], np.float64)),
                            [len(s.timestamps) for s in scenes]),
        "track_ids": pa.array([list(s.track_ids) for s in scenes], pa.list_(pa.string())),
        "object_types": _list(pa.array(_cat([s.object_types for s in scenes], np.int8)), n),
        "av_index": pa.array([s.av_index for s in scenes], pa.int32()),
        "agent_index": pa.array([s.agent_index for s in scenes], pa.int32()),
        "valid": _list(pa.array(_cat([s.valid for s in scenes], bool)), nt),
        "city_positions": _list(pa.array(_cat([s.city_positions for s in scenes], np.float64, (2,)).ravel()), 2 * nt),
        "rows_at_19": rows19_arr,  # Scene.rows_at_now under the format's (AV1) name
        "origin": _fixed(_cat([s.origin for s in scenes], np.float64, (2,)), 2),
        "theta": pa.array([float(s.theta) for s in scenes], pa.float64()),
        "positions": _list(pa.array(_cat([s.positions for s in scenes], np.float32, (steps, 2)).ravel()),
                           2 * steps * n),
        "padding_mask": _list(pa.array(_cat([s.padding_mask for s in scenes], bool, (steps,)).ravel()),
                              steps * n),
        "bos_mask": _list(pa.array(_cat([s.bos_mask for s in scenes], bool, (hist,)).ravel()),
                          hist * n),
        "rotate_angles": _list(pa.array(_cat([s.rotate_angles for s in scenes], np.float32)), n),
        "has_future": pa.array([s.y is not None for s in scenes], pa.bool_()),
        "lane_positions": _list(pa.array(_cat([s.lane_positions for s in scenes], np.float32, (2,)).ravel()),
                                2 * lanes),
        "lane_flags": _list(pa.array(_cat([_flags(s, m) for s, m in zip(scenes, implicit)], np.uint8)), lanes),
        "lane_vector_rest": _list(pa.array(_cat(rest, np.float32, (2,)).ravel()), [2 * len(r) for r in rest]),
        "lane_actor_lane": _u16_blobs([np.diff(s.lane_actor_index[0], prepend=0) for s in scenes]),
        "lane_actor_actor": _u16_blobs([s.lane_actor_index[1] for s in scenes]),
    }
    schema = schema_for(spec)
    if spec.name != ARGOVERSE1.name:
        missing = [s.seq_id for s in scenes if s.categories is None or s.scenario_id is None]
        if missing:
            raise AdmbenchError(f"scene {missing[0]}: a {spec.name} scene needs categories and scenario_id")
        cols["categories"] = _list(pa.array(_cat([s.categories for s in scenes], np.int8)), n)
        cols["scenario_id"] = pa.array([s.scenario_id for s in scenes], pa.string())
    return pa.Table.from_arrays([cols[f.name] for f in schema], schema=schema)


def check_schema(schema: pa.Schema, where: str, dataset: str | None = None) -> DatasetSpec:
    """Refuse a table/file written with another schema version or another column layout, or (with
    ``dataset``) holding another dataset's scenes; return the spec of the dataset it holds."""
    meta = schema.metadata or {}
    got = meta.get(VERSION_KEY)
    if got is None:
        raise AdmbenchError("not an admbench scene shard (no admbench.schema_version in its metadata)", where)
    name = schema_dataset(schema)
    if name not in SCHEMA_VERSIONS:
        raise AdmbenchError(f"shard of unknown dataset {name!r} (this admbench reads {', '.join(SCHEMA_VERSIONS)})",
                            where)
    want = SCHEMA_VERSIONS[name]
    if got != str(want).encode():
        raise AdmbenchError(
            f"scene schema version {got.decode(errors='replace')} (written by admbench "
            f"{meta.get(ADMBENCH_VERSION_KEY, b'?').decode(errors='replace')}); this admbench reads "
            f"version {want} for {name} shards: convert the data again", where)
    spec = dataset_spec(name)
    if dataset is not None and dataset_spec(dataset).name != spec.name:
        raise AdmbenchError(f"shard holds {spec.name} scenes, but {dataset_spec(dataset).name} scenes were "
                            "asked for (shards of two datasets cannot be mixed)", where)
    expected = schema_for(spec)
    for field in schema:
        if field.name not in expected.names or not field.type.equals(expected.field(field.name).type):
            raise AdmbenchError(f"column {field.name} ({field.type}) is not in the scene schema of this version",
                                where)
    if len(schema.names) == len(expected.names) and schema.names != expected.names:
        raise AdmbenchError("columns are not in the scene schema's order", where)
    return spec


# ---- decoding ------------------------------------------------------------------------------------


def _column(table: pa.Table, name: str) -> pa.Array:
    col = table.column(name)
    return col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)


def _list_parts(arr: pa.Array) -> tuple[np.ndarray, pa.Array]:
    """Offsets (from 0, int64) and the values of a (possibly sliced) ListArray."""
    off = arr.offsets.to_numpy().astype(np.int64)
    return off - off[0], arr.flatten()


def _np(arr: pa.Array, dtype, tail: tuple[int, ...] = ()) -> np.ndarray:
    while pa.types.is_fixed_size_list(arr.type):
        arr = arr.flatten()
    return arr.to_numpy(zero_copy_only=False).astype(dtype, copy=False).reshape(-1, *tail)


@dataclass
class SceneColumns:
    """S scenes as flat numpy columns: per-actor, per-lane, per-pair and per-(actor, step) arrays
    concatenated over scenes, with offsets. Pair indices are scene-local. Fields marked ``| None``
    are None when the table was read without their columns (the loader reads BATCH_COLUMNS only)."""

    dataset: str  # the spec name every scene shares (admbench.scene.spec)
    seq_id: np.ndarray  # int64 [S]
    city: list[str]
    split: list[str] | None
    source: list[str] | None
    av_index: np.ndarray  # int64 [S], scene-local
    agent_index: np.ndarray  # int64 [S], scene-local
    origin: np.ndarray  # float64 [S, 2]
    theta: np.ndarray  # float64 [S]
    has_future: np.ndarray  # bool [S]
    time_ptr: np.ndarray | None  # int64 [S+1] into timestamps
    timestamps: np.ndarray | None  # float64 [sum T]
    actor_ptr: np.ndarray  # int64 [S+1]
    object_types: np.ndarray | None  # int8 [N]
    step_ptr: np.ndarray | None  # int64 [S+1] into valid / city_positions (N*T per scene)
    valid: np.ndarray | None  # bool [sum N*T]
    city_positions: np.ndarray | None  # float64 [sum N*T, 2]
    positions: np.ndarray  # float32 [N, S, 2] (S = H + F of the dataset: 50 for AV1)
    padding_mask: np.ndarray  # bool [N, S]
    bos_mask: np.ndarray  # bool [N, H]
    rotate_angles: np.ndarray  # float32 [N]
    x: np.ndarray  # float32 [N, H, 2]
    y: np.ndarray  # float32 [N, F, 2] (zeros for scenes without future)
    lane_ptr: np.ndarray  # int64 [S+1]
    lane_positions: np.ndarray  # float32 [L, 2]
    lane_vectors: np.ndarray  # float32 [L, 2]
    is_intersections: np.ndarray  # bool [L]
    turn_directions: np.ndarray  # int8 [L]
    traffic_controls: np.ndarray  # bool [L]
    pair_ptr: np.ndarray  # int64 [S+1]
    pair_lane: np.ndarray  # int32 [E], scene-local lane segment (widened to int64 in Scene/Batch)
    pair_actor: np.ndarray  # int32 [E], scene-local actor
    lane_actor_vectors: np.ndarray | None  # float32 [E, 2]; None if decoded with pair_vectors=False
    rows19_ptr: np.ndarray | None  # int64 [S+1]
    rows_at_now: np.ndarray | None  # int64 [K]
    rows19_null: np.ndarray | None  # bool [S]
    track_ids: pa.Array | None  # ListArray<string> [S], decoded lazily (only Scene objects need it)
    categories: np.ndarray | None = None  # int8 [N], AV2 only
    scenario_id: list[str] | None = None  # AV2 only

    @property
    def spec(self) -> DatasetSpec:
        return dataset_spec(self.dataset)

    @property
    def num_scenes(self) -> int:
        return len(self.seq_id)


def _check_offsets(table: pa.Table, where: str, spec: DatasetSpec, actor_ptr, lane_ptr, step_ptr, time_ptr,
                   pair_ptr) -> None:
    """Every flat column must hold exactly (its width) x (its axis length) values in every row."""
    axes = {"N": actor_ptr, "L": lane_ptr, "NT": step_ptr, "E": pair_ptr}
    have = set(table.column_names)
    expect = {"object_types": ("N", 1), "track_ids": ("N", 1), "positions": ("N", 2 * spec.num_steps),
              "padding_mask": ("N", spec.num_steps), "bos_mask": ("N", spec.num_history), "valid": ("NT", 1),
              "city_positions": ("NT", 2), "lane_positions": ("L", 2), "lane_flags": ("L", 1),
              "categories": ("N", 1)}
    for name, (axis, width) in expect.items():
        if name not in have or axes[axis] is None:
            continue
        off = _list_parts(_column(table, name))[0]
        if not np.array_equal(off, width * axes[axis]):
            raise AdmbenchError(f"column {name} does not match the scene's {axis} count", where)
    if not np.array_equal(_u16_values(_column(table, "lane_actor_actor"))[0], pair_ptr):
        raise AdmbenchError("column lane_actor_actor does not match the scene's pair count", where)
    if step_ptr is None or time_ptr is None:
        return
    n, t = np.diff(actor_ptr), np.diff(time_ptr)
    if not np.array_equal(np.diff(step_ptr), n * t):
        raise AdmbenchError("column valid does not hold N*T entries per scene", where)


def _take_rows(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``values[index]`` for a C-contiguous float32 [M, 2] array, gathered as 8-byte items (numpy's
    row gather of 2-float rows is several times slower than a 1-D take)."""
    flat = np.ascontiguousarray(values, dtype=np.float32).view(np.float64).reshape(-1)
    return np.take(flat, index).view(np.float32).reshape(-1, 2)


def _undelta(delta: np.ndarray, ptr: np.ndarray) -> np.ndarray:
    """Per-scene cumulative sums of ``delta`` (each scene's first value is absolute), int32."""
    # the running sum never exceeds the table's segment count (each scene adds at most its last
    # lane index), far below 2**31 for any shard
    total = np.cumsum(delta, dtype=np.int32)
    before = np.concatenate([np.zeros(1, np.int32), total])[ptr[:-1]]  # sum before each scene's first pair
    return total - np.repeat(before, np.diff(ptr))


def pair_vectors(lane_positions: np.ndarray, lane_ptr: np.ndarray, positions19: np.ndarray,
                 actor_ptr: np.ndarray, pair_ptr: np.ndarray, pair_lane: np.ndarray,
                 pair_actor: np.ndarray) -> np.ndarray:
    """HiVT's lane_actor_vectors (start - actor position at 19, float32) for scene-local pairs."""
    counts = np.diff(pair_ptr)
    lane_global = pair_lane + np.repeat(lane_ptr[:-1], counts)
    actor_global = pair_actor + np.repeat(actor_ptr[:-1], counts)
    return _take_rows(lane_positions, lane_global) - _take_rows(positions19, actor_global)


def decode_table(table: pa.Table, where: str = "table", with_pair_vectors: bool = True,
                 dataset: str | None = None) -> SceneColumns:
    """The rows of a scene table as :class:`SceneColumns` (vectorised; x, y, lane vectors and
    lane-actor vectors reconstructed as described in the module docstring). ``table`` may hold
    only a subset of the columns (at least :data:`BATCH_COLUMNS`); the missing ones are None.
    ``with_pair_vectors=False`` leaves ``lane_actor_vectors`` None for a consumer that computes them
    for the pairs it gathers (the streaming loader: the same subtraction, on batch-sized arrays).
    ``dataset`` (a spec name) refuses a table of another dataset."""
    from admbench.scene.frames import local_frames  # the one definition of HiVT's rewrite

    spec = check_schema(table.schema, where, dataset)
    steps, hist = spec.num_steps, spec.num_history
    have = set(table.column_names)
    missing = [c for c in BATCH_COLUMNS if c not in have]
    if missing:
        raise AdmbenchError(f"scene table lacks columns {missing}", where)

    def opt(name: str, fn):
        return fn(_column(table, name)) if name in have else None

    actor_ptr, angles = _list_parts(_column(table, "rotate_angles"))
    lane_ptr, flags = _list_parts(_column(table, "lane_flags"))
    pair_ptr, lane_delta = _u16_values(_column(table, "lane_actor_lane"))
    time_ptr, ts = _list_parts(_column(table, "timestamps")) if "timestamps" in have else (None, None)
    step_ptr, valid = _list_parts(_column(table, "valid")) if "valid" in have else (None, None)
    _check_offsets(table, where, spec, actor_ptr, lane_ptr, step_ptr, time_ptr, pair_ptr)
    rows19_col = _column(table, "rows_at_19") if "rows_at_19" in have else None
    rows19_ptr, rows19 = _list_parts(rows19_col) if rows19_col is not None else (None, None)

    positions = _np(_list_parts(_column(table, "positions"))[1], np.float32, (steps, 2))
    padding = _np(_list_parts(_column(table, "padding_mask"))[1], bool, (steps,))
    x, y = local_frames(positions, padding, hist)
    lane_positions = _np(_list_parts(_column(table, "lane_positions"))[1], np.float32, (2,))
    flags = _np(flags, np.uint8)
    turn = ((flags >> FLAG_TURN_SHIFT) & 3).astype(np.int8)
    if (turn > 2).any():
        raise AdmbenchError("lane_flags holds a turn direction outside 0..2", where)
    lane_vectors = _expand_vectors(lane_positions, (flags & FLAG_IMPLICIT).astype(bool),
                                   _np(_list_parts(_column(table, "lane_vector_rest"))[1], np.float32, (2,)))
    pair_lane = _undelta(lane_delta, pair_ptr)
    pair_actor = _u16_values(_column(table, "lane_actor_actor"))[1].astype(np.int32)
    lane_actor_vectors = pair_vectors(lane_positions, lane_ptr, positions[:, spec.now], actor_ptr, pair_ptr,
                                      pair_lane, pair_actor) if with_pair_vectors else None
    return SceneColumns(
        dataset=spec.name,
        seq_id=_np(_column(table, "seq_id"), np.int64),
        city=_column(table, "city").to_pylist(),
        split=opt("split", lambda c: c.to_pylist()),
        source=opt("source", lambda c: c.to_pylist()),
        av_index=_np(_column(table, "av_index"), np.int64),
        agent_index=_np(_column(table, "agent_index"), np.int64),
        origin=_np(_column(table, "origin"), np.float64, (2,)),
        theta=_np(_column(table, "theta"), np.float64),
        has_future=_np(_column(table, "has_future"), bool),
        time_ptr=time_ptr,
        timestamps=None if ts is None else _np(ts, np.float64),
        actor_ptr=actor_ptr,
        object_types=opt("object_types", lambda c: _np(_list_parts(c)[1], np.int8)),
        step_ptr=step_ptr,
        valid=None if valid is None else _np(valid, bool),
        city_positions=opt("city_positions", lambda c: _np(_list_parts(c)[1], np.float64, (2,))),
        positions=positions,
        padding_mask=padding,
        bos_mask=_np(_list_parts(_column(table, "bos_mask"))[1], bool, (hist,)),
        rotate_angles=_np(angles, np.float32),
        x=x,
        y=y,
        lane_ptr=lane_ptr,
        lane_positions=lane_positions,
        lane_vectors=lane_vectors,
        is_intersections=(flags & FLAG_INTERSECTION).astype(bool),
        turn_directions=turn,
        traffic_controls=(flags & FLAG_TRAFFIC_CONTROL).astype(bool),
        pair_ptr=pair_ptr,
        pair_lane=pair_lane,
        pair_actor=pair_actor,
        lane_actor_vectors=lane_actor_vectors,
        rows19_ptr=rows19_ptr,
        rows_at_now=None if rows19 is None else _np(rows19, np.int64),
        rows19_null=None if rows19_col is None
        else np.asarray(rows19_col.is_null().to_numpy(zero_copy_only=False), dtype=bool),
        track_ids=opt("track_ids", lambda c: c),
        categories=opt("categories", lambda c: _np(_list_parts(c)[1], np.int8)),
        scenario_id=opt("scenario_id", lambda c: c.to_pylist()),
    )


def concat_columns(parts: Sequence[SceneColumns]) -> SceneColumns:
    """One SceneColumns holding the scenes of ``parts`` in order (offsets shifted)."""
    if len(parts) == 1:
        return parts[0]
    out = {}
    for f in dataclasses.fields(SceneColumns):
        values = [getattr(p, f.name) for p in parts]
        if f.name == "dataset":
            if len(set(values)) > 1:
                raise AdmbenchError(f"cannot join scenes of several datasets ({', '.join(sorted(set(values)))})")
            out[f.name] = values[0]
        elif any(v is None for v in values):
            out[f.name] = None
        elif f.name.endswith("_ptr"):
            shifted, base = [values[0]], values[0][-1]
            for v in values[1:]:
                shifted.append(v[1:] + base)
                base += v[-1]
            out[f.name] = np.concatenate(shifted)
        elif isinstance(values[0], list):
            out[f.name] = [x for v in values for x in v]
        elif isinstance(values[0], pa.Array):
            out[f.name] = pa.concat_arrays(values)
        else:
            out[f.name] = np.concatenate(values, axis=0)
    return SceneColumns(**out)


def columns_to_scenes(cols: SceneColumns) -> list[Scene]:
    """Slice decoded columns (all columns present) into Scene objects, each owning its arrays."""
    if (cols.track_ids is None or cols.city_positions is None or cols.rows19_null is None
            or cols.lane_actor_vectors is None):
        raise ValueError("columns_to_scenes needs a table read with all columns")
    tracks = cols.track_ids.to_pylist()
    out = []
    for i in range(cols.num_scenes):
        a0, a1 = cols.actor_ptr[i], cols.actor_ptr[i + 1]
        l0, l1 = cols.lane_ptr[i], cols.lane_ptr[i + 1]
        e0, e1 = cols.pair_ptr[i], cols.pair_ptr[i + 1]
        s0, s1 = cols.step_ptr[i], cols.step_ptr[i + 1]
        t = int(cols.time_ptr[i + 1] - cols.time_ptr[i])
        n = int(a1 - a0)
        out.append(Scene(
            seq_id=int(cols.seq_id[i]), city=cols.city[i], split=cols.split[i], source=cols.source[i],
            timestamps=cols.timestamps[cols.time_ptr[i]:cols.time_ptr[i + 1]].copy(),
            track_ids=tracks[i],
            object_types=cols.object_types[a0:a1].copy(),
            av_index=int(cols.av_index[i]), agent_index=int(cols.agent_index[i]),
            city_positions=cols.city_positions[s0:s1].reshape(n, t, 2).copy(),
            valid=cols.valid[s0:s1].reshape(n, t).copy(),
            origin=cols.origin[i].copy(), theta=float(cols.theta[i]),
            positions=cols.positions[a0:a1].copy(),
            padding_mask=cols.padding_mask[a0:a1].copy(),
            bos_mask=cols.bos_mask[a0:a1].copy(),
            rotate_angles=cols.rotate_angles[a0:a1].copy(),
            x=cols.x[a0:a1].copy(),
            y=cols.y[a0:a1].copy() if cols.has_future[i] else None,
            lane_positions=cols.lane_positions[l0:l1].copy(),
            lane_vectors=cols.lane_vectors[l0:l1].copy(),
            is_intersections=cols.is_intersections[l0:l1].copy(),
            turn_directions=cols.turn_directions[l0:l1].copy(),
            traffic_controls=cols.traffic_controls[l0:l1].copy(),
            lane_actor_index=np.stack([cols.pair_lane[e0:e1], cols.pair_actor[e0:e1]]).astype(np.int64),
            lane_actor_vectors=cols.lane_actor_vectors[e0:e1].copy(),
            rows_at_now=None if cols.rows19_null[i]
            else cols.rows_at_now[cols.rows19_ptr[i]:cols.rows19_ptr[i + 1]].copy(),
            dataset=cols.dataset,
            categories=None if cols.categories is None else cols.categories[a0:a1].copy(),
            scenario_id=None if cols.scenario_id is None else cols.scenario_id[i],
        ))
    return out


def table_to_scenes(table: pa.Table, dataset: str | None = None) -> list[Scene]:
    """The scenes of a table written by :func:`scenes_to_table`, identical to those given."""
    return columns_to_scenes(decode_table(table, dataset=dataset))
