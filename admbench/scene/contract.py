"""The in-memory scene: what one shard row holds, and what every writer and reader agrees on.

Field names and semantics follow HiVT's ``ArgoverseV1Dataset.process_argoverse`` (see
``../shared/reference/argoverse1.md`` section 3) so that numbers are comparable with the
literature; the raw city-frame tracks are kept beside them so that a scene can be re-framed
(the robustness study adds noise in the city frame and runs the same framing code again).

Shapes: N actors (those with a row in the first 20 timestamps, in HiVT's order), T timestamps
(50 for train/val/sample, 20 for test), L lane segments, E lane-actor pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admbench.errors import AdmbenchError

NUM_HISTORY = 20
NUM_FUTURE = 30
NUM_STEPS = NUM_HISTORY + NUM_FUTURE
RADIUS = 50.0  # metres: HiVT's local radius (lanes kept near actors; lane-actor and actor-actor edges)
OBJECT_TYPES = ("AV", "AGENT", "OTHERS")  # object_types holds indices into this tuple
TURN_DIRECTIONS = ("NONE", "LEFT", "RIGHT")  # turn_directions holds indices (HiVT: 0, 1, 2)


@dataclass
class Scene:
    """One Argoverse 1 scenario after HiVT's preprocessing, plus its raw tracks."""

    # identity
    seq_id: int
    city: str  # "MIA" | "PIT"
    split: str  # "train" | "val" | "test" | "sample"
    source: str  # file path, or "archive.tar.gz!member"
    timestamps: np.ndarray  # float64 [T], sorted unique TIMESTAMP values
    # actors
    track_ids: list[str]  # [N]
    object_types: np.ndarray  # int8 [N], index into OBJECT_TYPES
    av_index: int
    agent_index: int
    city_positions: np.ndarray  # float64 [N, T, 2], city frame, 0 where not observed
    valid: np.ndarray  # bool [N, T], a CSV row exists for (actor, step)
    # scene frame (HiVT: AV at step 19, heading of the AV's 18 -> 19 displacement)
    origin: np.ndarray  # float64 [2]
    theta: float
    # HiVT local frames (scene frame, float32)
    positions: np.ndarray  # float32 [N, 50, 2], 0 where padded (always 50 wide, as HiVT)
    padding_mask: np.ndarray  # bool [N, 50]
    bos_mask: np.ndarray  # bool [N, 20]
    rotate_angles: np.ndarray  # float32 [N]
    x: np.ndarray  # float32 [N, 20, 2], history step displacements
    y: np.ndarray | None  # float32 [N, 30, 2], future offsets from step 19; None for test
    # map (lane segments within the union of 50 m boxes around actors present at step 19)
    lane_positions: np.ndarray  # float32 [L, 2], segment starts
    lane_vectors: np.ndarray  # float32 [L, 2], segment end - start
    is_intersections: np.ndarray  # bool [L]
    turn_directions: np.ndarray  # int8 [L], index into TURN_DIRECTIONS
    traffic_controls: np.ndarray  # bool [L]
    lane_actor_index: np.ndarray  # int64 [2, E], rows (lane segment, actor)
    lane_actor_vectors: np.ndarray  # float32 [E, 2], lane start - actor position at step 19
    # actors with a CSV row at step 19, in file row order (see RawScene.rows_at_19); kept so that a
    # re-framed scene (raw_from_scene -> build_scene) orders lanes and pairs exactly as HiVT. Optional.
    rows_at_19: np.ndarray | None = None  # int64 [K]

    @property
    def num_actors(self) -> int:
        return len(self.track_ids)

    @property
    def num_lanes(self) -> int:
        return int(self.lane_positions.shape[0])

    @property
    def has_future(self) -> bool:
        return self.y is not None

    def validate(self) -> None:
        """Check every array's dtype and shape against the others; raise AdmbenchError naming the field."""
        n, t, lanes = self.num_actors, len(self.timestamps), self.num_lanes
        e = int(self.lane_actor_index.shape[1]) if self.lane_actor_index.ndim == 2 else -1
        expected: dict[str, tuple[tuple[int, ...], str]] = {
            "timestamps": ((t,), "float64"),
            "object_types": ((n,), "int8"),
            "city_positions": ((n, t, 2), "float64"),
            "valid": ((n, t), "bool"),
            "origin": ((2,), "float64"),
            "positions": ((n, NUM_STEPS, 2), "float32"),
            "padding_mask": ((n, NUM_STEPS), "bool"),
            "bos_mask": ((n, NUM_HISTORY), "bool"),
            "rotate_angles": ((n,), "float32"),
            "x": ((n, NUM_HISTORY, 2), "float32"),
            "lane_positions": ((lanes, 2), "float32"),
            "lane_vectors": ((lanes, 2), "float32"),
            "is_intersections": ((lanes,), "bool"),
            "turn_directions": ((lanes,), "int8"),
            "traffic_controls": ((lanes,), "bool"),
            "lane_actor_index": ((2, e), "int64"),
            "lane_actor_vectors": ((e, 2), "float32"),
        }
        if self.y is not None:
            expected["y"] = ((n, NUM_FUTURE, 2), "float32")
        where = f"scene {self.seq_id} ({self.source})"
        for name, (shape, dtype) in expected.items():
            arr = getattr(self, name)
            if not isinstance(arr, np.ndarray) or arr.shape != shape or arr.dtype != np.dtype(dtype):
                got = (arr.shape, str(arr.dtype)) if isinstance(arr, np.ndarray) else type(arr).__name__
                raise AdmbenchError(f"{where}: field {name} should be {dtype}{list(shape)}, got {got}")
        if t not in (NUM_HISTORY, NUM_STEPS):
            raise AdmbenchError(f"{where}: {t} timestamps (expected {NUM_HISTORY} or {NUM_STEPS})")
        if not (0 <= self.av_index < n and 0 <= self.agent_index < n):
            raise AdmbenchError(f"{where}: av_index/agent_index out of range for {n} actors")
        if e and (self.lane_actor_index.min() < 0 or self.lane_actor_index[0].max() >= lanes
                  or self.lane_actor_index[1].max() >= n):
            raise AdmbenchError(f"{where}: lane_actor_index points outside [0, L) x [0, N)")
        r19 = self.rows_at_19
        if r19 is not None and (not isinstance(r19, np.ndarray) or r19.ndim != 1 or r19.dtype != np.int64
                                or (r19.size and (r19.min() < 0 or r19.max() >= n))):
            raise AdmbenchError(f"{where}: field rows_at_19 should be int64[K] with values in [0, {n})")
