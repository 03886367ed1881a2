"""One Arrow table of the scene schema -> :class:`SceneColumns` (every column as one array with
offsets, checked against the dataset's time axis) -> scenes; what the readers and the batch loader
decode shards with."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.scene.spec import DatasetSpec, dataset_spec
from admbench.shards.arrow_schema import (
    BATCH_COLUMNS,
    FLAG_IMPLICIT,
    FLAG_INTERSECTION,
    FLAG_TRAFFIC_CONTROL,
    FLAG_TURN_SHIFT,
    check_schema,
)


def _expand_vectors(lane_positions: np.ndarray, implicit: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Inverse of :func:`implicit_vectors` (the same float32 subtraction, so bitwise equal)."""
    vectors = np.empty_like(lane_positions)
    vectors[:-1] = lane_positions[1:] - lane_positions[:-1]
    vectors[np.flatnonzero(~implicit)] = rest
    return vectors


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
