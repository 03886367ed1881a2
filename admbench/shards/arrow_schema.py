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

from collections.abc import Iterator, Mapping

import pyarrow as pa

from admbench import __version__
from admbench.errors import AdmbenchError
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
