"""Shard reader: a split's Parquet shards -> Batches straight from Arrow columns.

The shards come from :class:`admbench.shards.shardset.ShardSet` (the one strict reader: complete
manifest, names confined to the folder, every shard's size and sha256 checked on its first read
in the process, from the same bytes that are then decoded).

``SceneLoader`` never builds per-scene Python objects: each shard is decoded once into flat numpy
columns with offsets (:class:`admbench.shards.arrow_schema.SceneColumns`), and a batch is a handful of
vectorised gathers over them plus offset arithmetic. The result equals
``admbench.data.batch.collate`` of the same scenes (tested).

Order. With ``cache`` (the default for splits up to ``CACHE_LIMIT_BYTES`` of Parquet) the split is
decoded once and kept, and each epoch is a full permutation of all scenes (seeded by ``seed`` and
the epoch given to :meth:`SceneLoader.set_epoch`). Without it, shards are streamed one at a time:
the epoch shuffles the shard order and the scenes within each shard, so memory stays at about
two decoded shards (a batch may straddle a shard boundary).

DDP. Rank ``r`` of ``world_size`` takes positions ``r, r + W, ...`` of the epoch order truncated to
a multiple of W: the ranks' subsets are disjoint and of equal length (so every rank runs the same
number of steps); up to W - 1 scenes sit out an epoch, different ones each epoch when shuffled.
``drop_last`` drops a final incomplete batch.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import torch

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.shards.arrow_decode import SceneColumns, concat_columns, decode_table
from admbench.shards.arrow_schema import BATCH_COLUMNS
from admbench.shards.errors import ShardCorrupt
from admbench.shards.shardset import Shard, ShardSet

# decode-once cache by default up to this much Parquet (decoded batch columns take ~5x the bytes, so the
# cache stays near 1.3 GB at most; at 1 GiB a split just under the limit held ~5 GB, above the 4 GB a process may take)
CACHE_LIMIT_BYTES = 256 << 20


def _decode(shards: ShardSet, shard: Shard, columns: list[str] | None = None,
            with_pair_vectors: bool = True) -> SceneColumns:
    """One shard's columns, from bytes verified against the manifest, checked against its seq ids."""
    table = shards.read_table(shard, columns=columns)
    path = shard.file("parquet").path
    try:
        cols = decode_table(table, str(path), with_pair_vectors)
    except (pa.ArrowException, ValueError, IndexError) as exc:
        raise ShardCorrupt(f"corrupt Parquet shard ({exc})", path) from exc
    if not np.array_equal(cols.seq_id, np.asarray(shard.seq_ids, dtype=np.int64)):
        raise ShardCorrupt(f"holds seq ids {cols.seq_id[:5].tolist()}..., the manifest lists "
                           f"{list(shard.seq_ids[:5])}...", path)
    return cols


def _check_shapes(cols: SceneColumns, where: Path) -> None:
    """Scene.validate's cross-field checks, vectorised, for the batch path (column lengths against
    their axes were checked by decode_table)."""
    n = np.diff(cols.actor_ptr)
    bad = []
    if ((cols.av_index < 0) | (cols.av_index >= n) | (cols.agent_index < 0) | (cols.agent_index >= n)).any():
        bad.append("av_index/agent_index out of range")
    has = np.flatnonzero(np.diff(cols.pair_ptr) > 0)
    if has.size:
        starts = cols.pair_ptr[has]
        for values, limit in ((cols.pair_lane, np.diff(cols.lane_ptr)), (cols.pair_actor, n)):
            if np.minimum.reduceat(values, starts).min() < 0 or (np.maximum.reduceat(values, starts)
                                                                  >= limit[has]).any():
                bad.append("lane_actor_index outside [0, L) x [0, N)")
                break
    if bad:
        raise AdmbenchError("invalid scene arrays: " + "; ".join(bad), where)


# ---- batches straight from columns -----------------------------------------------------------------


def _ranges(ptr: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated element indices of the rows ``idx`` of a CSR ``ptr``, and the per-row counts."""
    starts, counts = ptr[idx], ptr[idx + 1] - ptr[idx]
    total = int(counts.sum())
    shift = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return shift + np.arange(total, dtype=np.int64), counts


def _gather(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``values[idx]`` along axis 0; [M, 2] float32 rows are moved as 8-byte items (much faster)."""
    if values.dtype == np.float32 and values.ndim == 2 and values.shape[1] == 2 and values.flags.c_contiguous:
        return np.take(values.view(np.float64).reshape(-1), idx).view(np.float32).reshape(-1, 2)
    return np.take(values, idx, axis=0)


def _offsets(counts: np.ndarray) -> np.ndarray:
    out = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=out[1:])
    return out


def batch_from_columns(groups: list[tuple[SceneColumns, np.ndarray]]) -> Batch:
    """One Batch of the scenes ``idx`` of each (columns, idx) group, in that order."""
    parts: dict[str, list] = {}

    def put(name: str, value) -> None:
        parts.setdefault(name, []).append(value)

    for cols, idx in groups:
        idx = np.asarray(idx, dtype=np.int64)
        a, n_act = _ranges(cols.actor_ptr, idx)
        lanes, n_lane = _ranges(cols.lane_ptr, idx)
        e, n_pair = _ranges(cols.pair_ptr, idx)
        put("n_act", n_act)
        put("n_lane", n_lane)
        put("n_pair", n_pair)
        for name in ("x", "positions", "padding_mask", "bos_mask", "rotate_angles", "y"):
            put(name, _gather(getattr(cols, name), a))
        for name in ("lane_positions", "lane_vectors", "is_intersections", "turn_directions", "traffic_controls"):
            put(name, _gather(getattr(cols, name), lanes))
        put("pair_lane", np.take(cols.pair_lane, e))
        put("pair_actor", np.take(cols.pair_actor, e))
        if cols.lane_actor_vectors is not None:
            put("lane_actor_vectors", _gather(cols.lane_actor_vectors, e))
        put("agent_index", cols.agent_index[idx])
        put("av_index", cols.av_index[idx])
        put("origin", cols.origin[idx])
        put("theta", cols.theta[idx])
        put("seq_id", cols.seq_id[idx])
        put("has_future", cols.has_future[idx])
        put("city", [cols.city[i] for i in idx.tolist()])

    def cat(name: str) -> np.ndarray:
        return parts[name][0] if len(parts[name]) == 1 else np.concatenate(parts[name], axis=0)

    n_act, n_lane, n_pair = cat("n_act"), cat("n_lane"), cat("n_pair")
    s = len(n_act)
    actor_ptr, lane_ptr = _offsets(n_act), _offsets(n_lane)
    pair_scene = np.repeat(np.arange(s, dtype=np.int64), n_pair)
    lane_actor_index = np.empty((2, len(pair_scene)), dtype=np.int64)
    np.add(cat("pair_lane"), lane_ptr[pair_scene], out=lane_actor_index[0])
    np.add(cat("pair_actor"), actor_ptr[pair_scene], out=lane_actor_index[1])
    positions = cat("positions")
    lane_positions = cat("lane_positions")
    if "lane_actor_vectors" in parts:
        lane_actor_vectors = cat("lane_actor_vectors")
    else:  # HiVT's subtraction, on the batch's own arrays
        lane_actor_vectors = (_gather(lane_positions, lane_actor_index[0])
                              - _gather(np.ascontiguousarray(positions[:, groups[0][0].spec.now]),
                                        lane_actor_index[1]))
    t = torch.from_numpy
    return Batch(
        num_scenes=s,
        actor_ptr=t(actor_ptr),
        actor_scene=t(np.repeat(np.arange(s, dtype=np.int64), n_act)),
        x=t(cat("x")),
        positions=t(positions),
        padding_mask=t(cat("padding_mask")),
        bos_mask=t(cat("bos_mask")),
        rotate_angles=t(cat("rotate_angles")),
        y=t(cat("y")) if cat("has_future").all() else None,
        agent_index=t(cat("agent_index") + actor_ptr[:-1]),
        av_index=t(cat("av_index") + actor_ptr[:-1]),
        lane_ptr=t(lane_ptr),
        lane_positions=t(lane_positions),
        lane_vectors=t(cat("lane_vectors")),
        is_intersections=t(cat("is_intersections").astype(np.int64)),
        turn_directions=t(cat("turn_directions").astype(np.int64)),
        traffic_controls=t(cat("traffic_controls").astype(np.int64)),
        lane_actor_index=t(lane_actor_index),
        lane_actor_vectors=t(lane_actor_vectors),
        origin=t(np.ascontiguousarray(cat("origin"), dtype=np.float64)),
        theta=t(np.ascontiguousarray(cat("theta"), dtype=np.float64)),
        seq_id=t(cat("seq_id")),
        city=[c for part in parts["city"] for c in part],
        dataset=groups[0][0].dataset,
    )


class SceneLoader:
    """Iterate a split's shards as :class:`Batch` es (see the module docstring for order and DDP)."""

    def __init__(self, shard_dir: str | Path | ShardSet, split: str, batch_size: int, shuffle: bool = False,
                 seed: int = 0, rank: int = 0, world_size: int = 1, drop_last: bool = False,
                 cache: bool | None = None) -> None:
        if batch_size < 1:
            raise ValueError("batch_size must be >= 1")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside [0, {world_size})")
        self.shardset = ShardSet.open(shard_dir)
        self.shardset.require_readable()
        info = self.shardset.split(split)
        self.split, self.shards = info.name, info.shards
        files = info.files("parquet")
        self.paths = [f.path for f in files]
        self.batch_size, self.shuffle, self.seed = batch_size, shuffle, seed
        self.rank, self.world_size, self.drop_last = rank, world_size, drop_last
        self.epoch = 0
        self.shard_sizes = np.array([s.num_scenes for s in self.shards], dtype=np.int64)
        self.shard_ptr = _offsets(self.shard_sizes)
        if cache is None:
            cache = sum(f.nbytes for f in files) <= CACHE_LIMIT_BYTES
        self.cache = cache
        self._merged: SceneColumns | None = None  # the cache: all shards as one SceneColumns

    @property
    def num_scenes_total(self) -> int:
        return int(self.shard_ptr[-1])

    @property
    def num_scenes(self) -> int:
        """Scenes this rank sees per epoch."""
        return self.num_scenes_total // self.world_size

    def __len__(self) -> int:
        n = self.num_scenes
        return n // self.batch_size if self.drop_last else -(-n // self.batch_size)

    def set_epoch(self, epoch: int) -> None:
        """Reseed the shuffle (call before each epoch, the same value on every rank)."""
        self.epoch = int(epoch)

    def columns(self, shard: int) -> SceneColumns:
        """The batch columns of one shard, decoded and checked."""
        # the cache keeps pair vectors (computed once); streaming computes them per batch
        cols = _decode(self.shardset, self.shards[shard], columns=BATCH_COLUMNS, with_pair_vectors=self.cache)
        _check_shapes(cols, self.paths[shard])
        return cols

    def cached_columns(self) -> SceneColumns:
        """The whole split decoded once (the cache), shards concatenated in order."""
        if self._merged is None:
            self._merged = concat_columns([self.columns(k) for k in range(len(self.paths))])
        return self._merged

    def order(self) -> np.ndarray:
        """This rank's global scene indices for the current epoch, in iteration order."""
        total = self.num_scenes_total
        if not self.shuffle:
            order = np.arange(total, dtype=np.int64)
        else:
            rng = np.random.default_rng([self.seed, self.epoch])
            if self.cache:
                order = rng.permutation(total).astype(np.int64)
            else:
                shards = rng.permutation(len(self.paths))
                order = np.concatenate([self.shard_ptr[k] + rng.permutation(int(self.shard_sizes[k]))
                                        for k in shards]).astype(np.int64) if total else np.zeros(0, np.int64)
        order = order[: total - total % self.world_size]
        return order[self.rank:: self.world_size]

    def __iter__(self) -> Iterator[Batch]:
        order = self.order()
        b = self.batch_size
        stop = len(order) - len(order) % b if self.drop_last else len(order)
        live: dict[int, SceneColumns] = {}
        for start in range(0, stop, b):
            chunk = order[start:start + b]
            if self.cache:
                yield batch_from_columns([(self.cached_columns(), chunk)])
                continue
            shard = np.searchsorted(self.shard_ptr, chunk, side="right") - 1
            groups = []
            # consecutive runs of the same shard keep the chunk's order
            cut = np.flatnonzero(np.diff(shard)) + 1
            for run_idx, run_shard in zip(np.split(chunk, cut), shard[np.concatenate([[0], cut])]):
                k = int(run_shard)
                if k not in live:  # streaming: keep only the shards this batch touches
                    live = {j: c for j, c in live.items() if j in set(shard.tolist())}
                    live[k] = self.columns(k)
                groups.append((live[k], run_idx - self.shard_ptr[k]))
            yield batch_from_columns(groups)
