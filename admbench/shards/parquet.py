"""Parquet scene shards: the training path (one row per scene, schema in admbench.shards.arrow_schema).

Written sorted by ``seq_id`` in row groups of ``row_group_size`` scenes with min/max statistics on
``seq_id``, so a reader asking for a few scenes decodes only the row groups that can hold them.
zstd everywhere, byte-stream-split on the float columns (it separates the bytes of each float into
streams: exponents and high mantissa bytes then compress well, which plain zstd on interleaved
floats does not achieve). Files are written under a temporary name and renamed when complete.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.shards.arrow_decode import table_to_scenes
from admbench.shards.arrow_encode import scenes_to_table
from admbench.shards.arrow_schema import FLOAT_COLUMNS, check_schema

# zstd level 1: on the synthetic AV2 city it wrote 256 scenes in 0.30-0.33 ms a scene against level 3's
# 0.40, for files 0.7 % larger (27.0 against 26.8 kB a scene; docs/shards-parquet.md)
ZSTD_LEVEL = 1


def _leaf_paths(schema: pa.Schema, names: Iterable[str]) -> list[str]:
    """Parquet leaf column paths (e.g. ``positions.list.element``) of top-level columns."""
    wanted = set(names)
    out = []
    for field in schema:
        if field.name not in wanted:
            continue
        t, path = field.type, [field.name]
        while pa.types.is_list(t) or pa.types.is_fixed_size_list(t) or pa.types.is_large_list(t):
            path += ["list", "element"]
            t = t.value_type
        out.append(".".join(path))
    return out


def write_parquet_table(table: pa.Table, path: Path, row_group_size: int = 1024) -> None:
    """Write a scene table (already sorted) to ``path`` atomically."""
    from admbench.core.atomic import write_atomic

    write_atomic(Path(path), lambda tmp: pq.write_table(
        table,
        tmp,
        row_group_size=row_group_size,
        compression="zstd",
        compression_level=ZSTD_LEVEL,
        use_dictionary=["city", "split"],
        use_byte_stream_split=_leaf_paths(table.schema, FLOAT_COLUMNS),
        write_statistics=["seq_id"],
        store_schema=True,
    ))


def write_parquet_shard(scenes: Sequence[Scene], path: Path, row_group_size: int = 1024) -> None:
    """Write ``scenes`` (any order; stored sorted by seq_id) as one Parquet shard at ``path``."""
    ordered = sorted(scenes, key=lambda s: s.seq_id)
    write_parquet_table(scenes_to_table(ordered), Path(path), row_group_size)


def open_parquet_shard(path: Path, data: bytes | pa.Buffer | None = None) -> pq.ParquetFile:
    """Open a shard (or its bytes, already read and verified, named by ``path``) and check its
    schema version and columns; AdmbenchError naming the file if not."""
    path = Path(path)
    if data is None and not path.is_file():
        raise AdmbenchError("shard file not found", path)
    try:
        pf = pq.ParquetFile(path if data is None else pa.BufferReader(data))
        schema = pf.schema_arrow
    except (pa.ArrowException, OSError) as exc:
        raise AdmbenchError(f"not a readable Parquet file ({exc})", path) from exc
    check_schema(schema, str(path))
    return pf


def _row_groups_for(pf: pq.ParquetFile, seq_ids: np.ndarray) -> list[int]:
    """Row groups whose seq_id statistics [min, max] contain at least one wanted id."""
    col = pf.schema_arrow.get_field_index("seq_id")
    groups = []
    for g in range(pf.metadata.num_row_groups):
        stats = pf.metadata.row_group(g).column(col).statistics
        if stats is None or not stats.has_min_max:
            groups.append(g)
            continue
        lo = np.searchsorted(seq_ids, stats.min, side="left")
        hi = np.searchsorted(seq_ids, stats.max, side="right")
        if hi > lo:
            groups.append(g)
    return groups


def read_parquet_table(path: Path, seq_ids: Iterable[int] | None = None,
                       columns: list[str] | None = None, data: bytes | pa.Buffer | None = None) -> pa.Table:
    """The shard's rows (all, or those whose seq_id is in ``seq_ids``, in file order) as a table
    (parsed from ``data`` when given: the file's bytes, read once and verified by the caller)."""
    pf = open_parquet_shard(path, data)
    try:
        if seq_ids is None:
            return pf.read(columns=columns)
        wanted = np.unique(np.asarray(list(seq_ids), dtype=np.int64))
        groups = _row_groups_for(pf, wanted)
        if not groups:
            empty = pf.schema_arrow.empty_table()  # this file's schema (AV1: SCHEMA)
            return empty if columns is None else empty.select(columns)
        table = pf.read_row_groups(groups, columns=columns)
        ids = table.column("seq_id").to_numpy() if "seq_id" in table.column_names else None
        if ids is None:
            ids = pf.read_row_groups(groups, columns=["seq_id"]).column("seq_id").to_numpy()
        return table.filter(pa.array(np.isin(ids, wanted)))
    except (pa.ArrowException, OSError) as exc:
        raise AdmbenchError(f"corrupt Parquet shard ({exc})", path) from exc


def read_parquet_shard(path: Path, seq_ids: Iterable[int] | None = None, data: bytes | pa.Buffer | None = None) -> list[Scene]:
    """The scenes of one shard (all, or those with the given seq ids), validated."""
    table = read_parquet_table(path, seq_ids, data=data)
    try:
        scenes = table_to_scenes(table)
    except (pa.ArrowException, ValueError) as exc:
        raise AdmbenchError(f"corrupt Parquet shard ({exc})", path) from exc
    for s in scenes:
        try:
            s.validate()
        except AdmbenchError as exc:
            raise AdmbenchError(str(exc), path) from exc
    return scenes
