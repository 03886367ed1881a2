"""The in-memory scene: what one shard row holds, and what every writer and reader agrees on.

Field names and semantics follow HiVT's ``ArgoverseV1Dataset.process_argoverse`` (see
``../shared/reference/argoverse1.md`` section 3) so that numbers are comparable with the
literature; the raw city-frame tracks are kept beside them so that a scene can be re-framed
(the robustness study adds noise in the city frame and runs the same framing code again).

Shapes: N actors (those with a row in the observed window, in HiVT's order), T timestamps
(spec.num_steps for train/val/sample, spec.num_history for test), L lane segments, E lane-actor
pairs. H = spec.num_history, F = spec.num_future, S = H + F of the scene's dataset
(:mod:`admbench.scene.spec`: 20 / 30 for Argoverse 1, 50 / 60 for Argoverse 2). Names ending in
``_19`` are AV1's spelling of "at step ``spec.now``".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admbench.errors import AdmbenchError
from admbench.scene.limits import MAX_CITY_COORD, MAX_LANE_SEGMENTS, MAX_TRACKS
from admbench.scene.spec import ARGOVERSE1, DatasetSpec, dataset_spec

# Argoverse 1's time axis, kept as names for AV1-only code; dataset-neutral code reads scene.spec
NUM_HISTORY = ARGOVERSE1.num_history
NUM_FUTURE = ARGOVERSE1.num_future
NUM_STEPS = ARGOVERSE1.num_steps
RADIUS = 50.0  # metres: HiVT's local radius (lanes kept near actors; lane-actor and actor-actor edges)
OBJECT_TYPES = ARGOVERSE1.object_types  # AV1's object_types hold indices into this tuple
TURN_DIRECTIONS = ("NONE", "LEFT", "RIGHT")  # turn_directions holds indices (HiVT: 0, 1, 2)
# av2.datasets.motion_forecasting.data_schema.TrackCategory values (index = value)
TRACK_CATEGORIES = ("fragment", "unscored", "scored", "focal")


@dataclass
class Scene:
    """One scenario after HiVT's preprocessing, plus its raw tracks (AV1, or AV2 with its horizon)."""

    # identity
    seq_id: int
    city: str  # AV1 "MIA" | "PIT"; AV2 "austin", "pittsburgh", ...
    split: str  # "train" | "val" | "test" | "sample"
    source: str  # file path, or "archive.tar.gz!member"
    timestamps: np.ndarray  # float64 [T], sorted unique TIMESTAMP values
    # actors
    track_ids: list[str]  # [N]
    object_types: np.ndarray  # int8 [N], index into spec.object_types
    av_index: int
    agent_index: int  # AV1 the AGENT, AV2 the focal track
    city_positions: np.ndarray  # float64 [N, T, 2], city frame, 0 where not observed
    valid: np.ndarray  # bool [N, T], a CSV row exists for (actor, step)
    # scene frame (HiVT: AV at step now, heading of the AV's now-1 -> now displacement)
    origin: np.ndarray  # float64 [2]
    theta: float
    # HiVT local frames (scene frame, float32)
    positions: np.ndarray  # float32 [N, S, 2], 0 where padded (always S wide, as HiVT)
    padding_mask: np.ndarray  # bool [N, S]
    bos_mask: np.ndarray  # bool [N, H]
    rotate_angles: np.ndarray  # float32 [N]
    x: np.ndarray  # float32 [N, H, 2], history step displacements
    y: np.ndarray | None  # float32 [N, F, 2], future offsets from step now; None for test
    # map (lane segments within the union of 50 m boxes around actors present at step now)
    lane_positions: np.ndarray  # float32 [L, 2], segment starts
    lane_vectors: np.ndarray  # float32 [L, 2], segment end - start
    is_intersections: np.ndarray  # bool [L]
    turn_directions: np.ndarray  # int8 [L], index into TURN_DIRECTIONS
    traffic_controls: np.ndarray  # bool [L]
    lane_actor_index: np.ndarray  # int64 [2, E], rows (lane segment, actor)
    lane_actor_vectors: np.ndarray  # float32 [E, 2], lane start - actor position at step now
    # actors with a CSV row at step 19, in file row order (see RawScene.rows_at_19); kept so that a
    # re-framed scene (raw_from_scene -> build_scene) orders lanes and pairs exactly as HiVT. Optional.
    rows_at_19: np.ndarray | None = None  # int64 [K]
    # which dataset (a key of admbench.scene.spec.SPECS): fixes H, F and the object-type vocabulary
    dataset: str = ARGOVERSE1.name
    # AV2 only: track category per actor (0 fragment, 1 unscored, 2 scored, 3 focal; see
    # TRACK_CATEGORIES) and the scenario's UUID (seq_id is then derived from it)
    categories: np.ndarray | None = None  # int8 [N]
    scenario_id: str | None = None

    def _check_values(self, where: str) -> None:
        """Finite numbers everywhere, and city positions within the city frame: a shard holding a NaN
        or a 1e300 (written by hand, or by a converter without the readers' bounds) is refused where
        it is read instead of turning into NaN metrics. One vectorised pass per array."""
        for name in ("timestamps", "city_positions", "origin", "positions", "rotate_angles", "x", "y",
                     "lane_positions", "lane_vectors", "lane_actor_vectors"):
            arr = getattr(self, name)
            # a sum is NaN or infinite when any term is (or when it overflows, which values this far
            # inside the bounds cannot): one reduction, no boolean temporary
            if arr is not None and not np.isfinite(np.add.reduce(arr, axis=None)):
                raise AdmbenchError(f"{where}: field {name} holds a non-finite value")
        if not np.isfinite(self.theta):
            raise AdmbenchError(f"{where}: field theta is not finite")
        if self.city_positions.size and max(-self.city_positions.min(), self.city_positions.max()) > MAX_CITY_COORD:
            raise AdmbenchError(f"{where}: field city_positions leaves the city frame "
                                f"(|x|, |y| <= {MAX_CITY_COORD:.0f} m)")

    @property
    def spec(self) -> DatasetSpec:
        return dataset_spec(self.dataset)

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
        spec = self.spec
        hist, fut, steps = spec.num_history, spec.num_future, spec.num_steps
        n, t, lanes = self.num_actors, len(self.timestamps), self.num_lanes
        e = int(self.lane_actor_index.shape[1]) if self.lane_actor_index.ndim == 2 else -1
        expected: dict[str, tuple[tuple[int, ...], str]] = {
            "timestamps": ((t,), "float64"),
            "object_types": ((n,), "int8"),
            "city_positions": ((n, t, 2), "float64"),
            "valid": ((n, t), "bool"),
            "origin": ((2,), "float64"),
            "positions": ((n, steps, 2), "float32"),
            "padding_mask": ((n, steps), "bool"),
            "bos_mask": ((n, hist), "bool"),
            "rotate_angles": ((n,), "float32"),
            "x": ((n, hist, 2), "float32"),
            "lane_positions": ((lanes, 2), "float32"),
            "lane_vectors": ((lanes, 2), "float32"),
            "is_intersections": ((lanes,), "bool"),
            "turn_directions": ((lanes,), "int8"),
            "traffic_controls": ((lanes,), "bool"),
            "lane_actor_index": ((2, e), "int64"),
            "lane_actor_vectors": ((e, 2), "float32"),
        }
        if self.y is not None:
            expected["y"] = ((n, fut, 2), "float32")
        if self.categories is not None:
            expected["categories"] = ((n,), "int8")
        where = f"scene {self.seq_id} ({self.source})"
        for name, (shape, dtype) in expected.items():
            arr = getattr(self, name)
            if not isinstance(arr, np.ndarray) or arr.shape != shape or arr.dtype != np.dtype(dtype):
                got = (arr.shape, str(arr.dtype)) if isinstance(arr, np.ndarray) else type(arr).__name__
                raise AdmbenchError(f"{where}: field {name} should be {dtype}{list(shape)}, got {got}")
        if t not in (hist, steps):
            raise AdmbenchError(f"{where}: {t} timestamps (expected {hist} or {steps} for {spec.name})")
        if self.object_types.size and (self.object_types.min() < 0
                                        or self.object_types.max() >= len(spec.object_types)):
            raise AdmbenchError(f"{where}: object_types outside [0, {len(spec.object_types)}) for {spec.name}")
        if self.categories is not None and self.categories.size and (
                self.categories.min() < 0 or self.categories.max() >= len(TRACK_CATEGORIES)):
            raise AdmbenchError(f"{where}: categories outside [0, {len(TRACK_CATEGORIES)})")
        if not (0 <= self.av_index < n and 0 <= self.agent_index < n):
            raise AdmbenchError(f"{where}: av_index/agent_index out of range for {n} actors")
        if e and (self.lane_actor_index.min() < 0 or self.lane_actor_index[0].max() >= lanes
                  or self.lane_actor_index[1].max() >= n):
            raise AdmbenchError(f"{where}: lane_actor_index points outside [0, L) x [0, N)")
        if n > MAX_TRACKS or lanes > MAX_LANE_SEGMENTS:
            raise AdmbenchError(f"{where}: {n} actors and {lanes} lane segments (a scene holds at most "
                                f"{MAX_TRACKS} and {MAX_LANE_SEGMENTS})")
        self._check_values(where)
        r19 = self.rows_at_19
        if r19 is not None and (not isinstance(r19, np.ndarray) or r19.ndim != 1 or r19.dtype != np.int64
                                or (r19.size and (r19.min() < 0 or r19.max() >= n))):
            raise AdmbenchError(f"{where}: field rows_at_19 should be int64[K] with values in [0, {n})")
