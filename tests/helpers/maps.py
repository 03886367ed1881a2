"""Map stand-ins with the CityMap calls the converter and the evaluation make."""

from __future__ import annotations

import numpy as np

from admbench.scene.contract import TURN_DIRECTIONS
from tests.helpers.rows import BASE


class ToyMap:
    """A CityMap-like lane table: Manhattan box query on each lane's centerline bbox +- 1.9 m."""

    def __init__(self, lanes: list[tuple[int, np.ndarray, bool, str, bool]]) -> None:
        self.lane_ids = np.array([lane[0] for lane in lanes], dtype=np.int64)
        self.lines = [np.asarray(lane[1], dtype=np.float64) for lane in lanes]
        counts = [len(c) for c in self.lines]
        self.centerline_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.centerline_points = np.concatenate(self.lines) if lanes else np.zeros((0, 2))
        self.is_intersections = np.array([lane[2] for lane in lanes], dtype=bool)
        self.turn_directions = np.array([TURN_DIRECTIONS.index(lane[3]) for lane in lanes], dtype=np.int8)
        self.traffic_controls = np.array([lane[4] for lane in lanes], dtype=bool)
        self.bbox = np.array([[*(c.min(0) - 1.9), *(c.max(0) + 1.9)] for c in self.lines]).reshape(-1, 4)
        self.attrs = {lane[0]: lane[2:] for lane in lanes}
        self.line_of = {lane[0]: self.lines[i] for i, lane in enumerate(lanes)}

    def lane_rows_in_boxes(self, xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        b = self.bbox
        hit = ((b[None, :, 0] <= xy[:, None, 0] + radius) & (b[None, :, 2] >= xy[:, None, 0] - radius)
               & (b[None, :, 1] <= xy[:, None, 1] + radius) & (b[None, :, 3] >= xy[:, None, 1] - radius))
        q, lane = np.nonzero(hit)
        return q.astype(np.int64), lane.astype(np.int64)

    # the ArgoverseMap calls HiVT makes, for the reference
    def get_lane_ids_in_xy_bbox(self, x: float, y: float, radius: float) -> list[int]:
        _, rows = self.lane_rows_in_boxes(np.array([[x, y]]), radius)
        return [int(self.lane_ids[r]) for r in rows]

    def centerline_of(self, lane_id: int) -> np.ndarray:
        return self.line_of[lane_id]

    def attributes_of(self, lane_id: int) -> tuple[bool, str, bool]:
        return self.attrs[lane_id]


def lane(lane_id, *points, inter=False, turn="NONE", tc=False):
    """One ToyMap lane; ``points`` are offsets from ``BASE``."""
    return (lane_id, np.array([[BASE[0] + px, BASE[1] + py] for px, py in points]), inter, turn, tc)


def random_map(rng: np.random.Generator, n: int = 40) -> ToyMap:
    """``n`` random polyline lanes around ``BASE`` with random attributes and distinct ids."""
    lanes = []
    for k in range(n):
        p0 = rng.uniform(-150, 150, 2)
        pts = p0 + np.cumsum(rng.uniform(-6, 6, (int(rng.integers(2, 10)), 2)), axis=0)
        lanes.append(lane(int(rng.integers(1, 10**7)) * 8 + k, *map(tuple, pts), inter=bool(rng.random() < 0.3),
                          turn=TURN_DIRECTIONS[int(rng.integers(0, 3))], tc=bool(rng.random() < 0.2)))
    return ToyMap(lanes)


class NoLanes:
    """A city map with no lanes (build_scene keeps such a scene) and drivable area where x > limit."""

    def __init__(self, limit: float = -np.inf) -> None:
        self.limit = limit

    def lane_rows_in_boxes(self, xy, radius):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)

    def on_drivable_area(self, xy: np.ndarray) -> np.ndarray:
        return xy[:, 0] > self.limit

    def __getitem__(self, city: str) -> NoLanes:
        return self
