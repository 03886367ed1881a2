"""A batch of variable-size scenes: actors and lane segments concatenated, with offsets.

This is PyG-style batching without PyG: per-actor tensors are stacked along one actor axis,
per-lane tensors along one lane axis, and every index that points at actors or lanes is shifted
to the batch-global numbering (as PyG's ``__inc__`` does for HiVT's ``TemporalData``). Agent-agent
edges are not stored; the encoder builds them from ``positions``/``padding_mask`` and
``actor_scene`` (only actors of the same scene interact).

Time axis: H = ``num_history`` observed steps, F = ``num_future`` future steps, S = H + F, read from
the arrays themselves (20 / 30 for Argoverse 1, 50 / 60 for Argoverse 2); every scene of a batch
belongs to one dataset (``dataset``, a key of :data:`admbench.scene.spec.SPECS`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import torch

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.scene.spec import ARGOVERSE1, DatasetSpec, dataset_spec


@dataclass
class Batch:
    """S scenes, N actors, L lane segments, E lane-actor pairs (all batch-global)."""

    num_scenes: int
    actor_ptr: torch.Tensor  # int64 [S+1]: actors of scene s are actor_ptr[s]:actor_ptr[s+1]
    actor_scene: torch.Tensor  # int64 [N]: scene of each actor
    x: torch.Tensor  # float32 [N, H, 2]
    positions: torch.Tensor  # float32 [N, S, 2]
    padding_mask: torch.Tensor  # bool [N, S]
    bos_mask: torch.Tensor  # bool [N, H]
    rotate_angles: torch.Tensor  # float32 [N]
    y: torch.Tensor | None  # float32 [N, F, 2] (None for test)
    agent_index: torch.Tensor  # int64 [S], global actor index of each scene's AGENT
    av_index: torch.Tensor  # int64 [S], global actor index of each scene's AV
    lane_ptr: torch.Tensor  # int64 [S+1]
    lane_positions: torch.Tensor  # float32 [L, 2]
    lane_vectors: torch.Tensor  # float32 [L, 2]
    is_intersections: torch.Tensor  # int64 [L] (0/1, for embedding lookup)
    turn_directions: torch.Tensor  # int64 [L] (0 NONE, 1 LEFT, 2 RIGHT)
    traffic_controls: torch.Tensor  # int64 [L] (0/1)
    lane_actor_index: torch.Tensor  # int64 [2, E], global (lane segment, actor)
    lane_actor_vectors: torch.Tensor  # float32 [E, 2]
    origin: torch.Tensor  # float64 [S, 2]
    theta: torch.Tensor  # float64 [S]
    seq_id: torch.Tensor  # int64 [S]
    city: list[str]  # [S]
    dataset: str = ARGOVERSE1.name  # the scenes' dataset (admbench.scene.spec)

    @property
    def spec(self) -> DatasetSpec:
        return dataset_spec(self.dataset)

    @property
    def num_history(self) -> int:
        """Observed steps H (the last, ``num_history - 1``, is the frame of the local forecasts)."""
        return int(self.x.shape[1])

    @property
    def num_future(self) -> int:
        """Future steps F = S - H."""
        return int(self.positions.shape[1]) - int(self.x.shape[1])

    @property
    def num_actors(self) -> int:
        return int(self.x.shape[0])

    @property
    def num_lanes(self) -> int:
        return int(self.lane_positions.shape[0])

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        """The same batch with every tensor on ``device``."""
        moved = {}
        for f in fields(self):
            value = getattr(self, f.name)
            moved[f.name] = value.to(device, non_blocking=non_blocking) if torch.is_tensor(value) else value
        return Batch(**moved)


def _offsets(counts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def collate(scenes: Sequence[Scene]) -> Batch:
    """Batch a list of in-memory scenes (the reference path; shard readers may build Batch directly
    from Arrow columns, and must give the identical result)."""
    if not scenes:
        raise ValueError("collate() needs at least one scene")
    n_act = np.array([s.num_actors for s in scenes], dtype=np.int64)
    n_lane = np.array([s.num_lanes for s in scenes], dtype=np.int64)
    actor_ptr, lane_ptr = _offsets(n_act), _offsets(n_lane)
    has_future = all(s.y is not None for s in scenes)
    datasets = sorted({s.dataset for s in scenes})
    if len(datasets) > 1:
        raise AdmbenchError(f"one batch cannot mix datasets ({', '.join(datasets)})")
    lai = np.concatenate(
        [s.lane_actor_index + np.array([[lane_ptr[i]], [actor_ptr[i]]]) for i, s in enumerate(scenes)], axis=1
    )

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(s, name) for s in scenes], axis=0)

    t = torch.from_numpy
    return Batch(
        num_scenes=len(scenes),
        actor_ptr=t(actor_ptr),
        actor_scene=t(np.repeat(np.arange(len(scenes), dtype=np.int64), n_act)),
        x=t(cat("x")),
        positions=t(cat("positions")),
        padding_mask=t(cat("padding_mask")),
        bos_mask=t(cat("bos_mask")),
        rotate_angles=t(cat("rotate_angles")),
        y=t(cat("y")) if has_future else None,
        agent_index=t(np.array([s.agent_index for s in scenes], dtype=np.int64) + actor_ptr[:-1]),
        av_index=t(np.array([s.av_index for s in scenes], dtype=np.int64) + actor_ptr[:-1]),
        lane_ptr=t(lane_ptr),
        lane_positions=t(cat("lane_positions").reshape(-1, 2)),
        lane_vectors=t(cat("lane_vectors").reshape(-1, 2)),
        is_intersections=t(cat("is_intersections").astype(np.int64)),
        turn_directions=t(cat("turn_directions").astype(np.int64)),
        traffic_controls=t(cat("traffic_controls").astype(np.int64)),
        lane_actor_index=t(lai.astype(np.int64).reshape(2, -1)),
        lane_actor_vectors=t(cat("lane_actor_vectors").reshape(-1, 2)),
        origin=t(np.stack([s.origin for s in scenes]).astype(np.float64)),
        theta=t(np.array([s.theta for s in scenes], dtype=np.float64)),
        seq_id=t(np.array([s.seq_id for s in scenes], dtype=np.int64)),
        city=[s.city for s in scenes],
        dataset=datasets[0],
    )

