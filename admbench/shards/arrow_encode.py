"""Scenes -> one Arrow table of the scene schema (:mod:`admbench.shards.arrow_schema`): per-scene
arrays concatenated into list columns with offsets, lane vectors stored once (the implicit ones
recomputed on reading), small integer tensors as uint16 blobs."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.scene.spec import ARGOVERSE1, DatasetSpec, dataset_spec
from admbench.shards.arrow_schema import (
    FLAG_IMPLICIT,
    FLAG_INTERSECTION,
    FLAG_TRAFFIC_CONTROL,
    FLAG_TURN_SHIFT,
    schema_for,
)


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
