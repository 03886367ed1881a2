"""An Argoverse 2 scenario map as flat arrays, behind the AV1 map API: the container both map
readers fill (:mod:`admbench.maps.argoverse2_plain`, the fast one; :mod:`admbench.maps.argoverse2_json`,
Python's ``json`` with a named error for every defect).

:class:`Av2LogMap` answers the same questions as :class:`~admbench.maps.hdmap.CityMap`, so the
HiVT framing (:func:`admbench.scene.frames.build_scene`) runs on it unchanged: ``lane_ids``,
``centerline_ptr`` / ``centerline_points``, ``is_intersections``, ``turn_directions``,
``traffic_controls`` and the box query ``lane_rows_in_boxes``. AV2 lanes have no turn direction
and no traffic-control flag (the attributes do not exist in the format), so those two arrays are
NONE / False for every lane, and AV2's own attributes (lane type, mark types, boundaries,
crossings) are kept beside them.

* **Box query**: a lane's box is the min/max over its centerline and both boundaries; a lane is
  returned for a query point when that box overlaps the square ``[x - r, x + r] x [y - r, y + r]``
  (touching counts), by the same exact grid index as AV1's halluc-bbox query. This is a
  superset of ``av2``'s ``get_nearby_lane_segments`` (any boundary waypoint within L-inf radius
  ``r``), which the tests check; rows come back in JSON order, the order ``av2`` iterates lanes.
* Drivable-area polygons are kept as listed (``av2`` appends the first vertex again to close the
  ring; :meth:`Av2LogMap.drivable_area` does the same).
* av2's centerline of a lane (:mod:`admbench.maps.av2_centerline`, from its two boundaries) takes
  the place of the archive's for the lanes a reader marks, or for every lane
  (:meth:`Av2LogMap.use_av2_centerlines`).
"""

from __future__ import annotations

from typing import NoReturn

import numpy as np

from admbench.errors import AdmbenchError
from admbench.maps.lane_index import DEFAULT_CELL_SIZE, LaneBoxIndex, query_all, rows_of_ids

LANE_TYPES: tuple[str, ...] = ("VEHICLE", "BIKE", "BUS")  # av2.map.lane_segment.LaneType
LANE_MARK_TYPES: tuple[str, ...] = (  # av2.map.lane_segment.LaneMarkType, declaration order
    "DASH_SOLID_YELLOW", "DASH_SOLID_WHITE", "DASHED_WHITE", "DASHED_YELLOW", "DOUBLE_SOLID_YELLOW",
    "DOUBLE_SOLID_WHITE", "DOUBLE_DASH_YELLOW", "DOUBLE_DASH_WHITE", "SOLID_YELLOW", "SOLID_WHITE",
    "SOLID_DASH_WHITE", "SOLID_DASH_YELLOW", "SOLID_BLUE", "NONE", "UNKNOWN",
)
BRUTE_FORCE_LANES = 1024
"""Up to this many lanes the box query tests every lane (a scenario map has a few hundred): the same
pairs as the grid index, without the cost of building one per scenario."""


class Av2LogMap:
    """One scenario's vector map (L lanes in JSON order, D drivable areas, C pedestrian crossings).

    Arrays (``*_ptr`` are CSR offsets into the matching ``*_points``, float64 [P, 3] x, y, z):

    - ``lane_ids`` int64 [L]; ``lane_types`` int8 [L] (index into :data:`LANE_TYPES`);
      ``is_intersections`` bool [L]; ``left_mark_types`` / ``right_mark_types`` int8 [L] (index
      into :data:`LANE_MARK_TYPES`); ``l_neighbors`` / ``r_neighbors`` int64 [L] (-1 = null)
    - ``centerline_ptr`` / ``centerline_points``, ``left_ptr`` / ``left_points``, ``right_ptr`` /
      ``right_points``: the three polylines of each lane
    - ``predecessor_ptr`` / ``predecessor_ids``, ``successor_ptr`` / ``successor_ids``: lane ids
      in file order (they may name lanes outside this scenario's map, as the real files do)
    - ``turn_directions`` int8 [L] (all 0 = NONE), ``traffic_controls`` bool [L] (all False):
      the AV1 attributes AV2 lacks, so that AV1 lane features have a value
    - ``bboxes`` float64 [L, 4]: the box the lane query tests (see the module docstring)
    - ``drivable_ids`` int64 [D], ``drivable_ptr`` / ``drivable_points``
    - ``crossing_ids`` int64 [C], ``edge1_ptr`` / ``edge1_points``, ``edge2_ptr`` / ``edge2_points``

    ``num_lanes_without_centerline``: the lanes the archive gave no ``centerline`` (they carry av2's).
    """

    def __init__(self, name: str, arrays: dict[str, np.ndarray], cell_size: float = DEFAULT_CELL_SIZE, *,
                 derive_centerlines: np.ndarray | None = None) -> None:
        """The map from a reader's checked arrays (the attributes listed above, less ``bboxes``).
        ``derive_centerlines`` (bool [L]) marks lanes without a centerline of their own: the
        centerline arrays then hold only the other lanes', and the marked ones get av2's from
        their boundaries."""
        self.name = name
        for key, value in arrays.items():
            setattr(self, key, value)
        self.num_lanes_without_centerline = 0
        if derive_centerlines is not None and derive_centerlines.any():
            self.num_lanes_without_centerline = int(derive_centerlines.sum())
            self._splice_av2_centerlines(derive_centerlines)
        self._finish(cell_size)

    def _fail(self, message: str) -> NoReturn:
        raise AdmbenchError(message, self.name)

    def _splice_av2_centerlines(self, lanes: np.ndarray) -> None:
        """Give the lanes marked in ``lanes`` (bool [L]) av2's centerline from their boundaries
        (:mod:`admbench.maps.av2_centerline`); the others keep theirs (``centerline_ptr`` /
        ``centerline_points`` hold, on entry, the kept lanes' polylines only)."""
        from admbench.maps.av2_centerline import midpoint_centerlines

        c_ptr, c_pts = midpoint_centerlines(self.left_ptr, self.left_points, self.right_ptr, self.right_points)
        per_lane = c_pts.reshape(len(lanes), -1, 3)
        bad = lanes & ~np.isfinite(per_lane).all(axis=(1, 2))
        if bad.any():
            self._fail(f"lane {self.lane_ids[int(np.flatnonzero(bad)[0])]}: a boundary repeats a point, so av2's "
                       "centerline of it is not finite")
        kept_len = np.diff(self.centerline_ptr)
        lengths = np.diff(c_ptr)
        lengths[~lanes] = kept_len
        ptr = np.zeros(len(lengths) + 1, dtype=np.int64)
        np.cumsum(lengths, out=ptr[1:])
        points = np.empty((int(ptr[-1]), 3), dtype=np.float64)
        own = np.repeat(~lanes, lengths)
        points[own] = self.centerline_points
        points[~own] = per_lane[lanes].reshape(-1, 3)
        self.centerline_ptr, self.centerline_points = ptr, points

    def use_av2_centerlines(self) -> Av2LogMap:
        """Replace every lane's centerline by av2's ``get_lane_segment_centerline`` (10 points from the
        boundaries) and rebuild the lane boxes; returns the map (``convert --centerline av2``)."""
        self.centerline_ptr = np.zeros(1, dtype=np.int64)
        self.centerline_points = np.zeros((0, 3))
        self._splice_av2_centerlines(np.ones(self.num_lanes, dtype=bool))
        self._finish(self.cell_size)
        return self

    def _finish(self, cell_size: float) -> None:
        """What follows from the parsed arrays: lane boxes, the id lookup, the box query."""
        self.bboxes = self._lane_boxes()
        self._sorted_ids = np.argsort(self.lane_ids, kind="stable")
        self.cell_size = cell_size
        self._index: LaneBoxIndex | None = None

    @property
    def index(self) -> LaneBoxIndex:
        """The grid index over the lane boxes, built on first use (the box query of a map this
        small compares every lane instead, see :meth:`lane_rows_in_boxes`)."""
        if self._index is None:
            self._index = LaneBoxIndex(self.bboxes, self.cell_size)
        return self._index

    def _lane_boxes(self) -> np.ndarray:
        num = len(self.lane_ids)
        boxes = np.empty((num, 4), dtype=np.float64)
        if num == 0:
            return boxes
        lo = np.full((num, 2), np.inf)
        hi = np.full((num, 2), -np.inf)
        for ptr, pts in ((self.centerline_ptr, self.centerline_points), (self.left_ptr, self.left_points),
                         (self.right_ptr, self.right_points)):
            starts = ptr[:-1]
            lo = np.minimum(lo, np.minimum.reduceat(pts[:, :2], starts, axis=0))
            hi = np.maximum(hi, np.maximum.reduceat(pts[:, :2], starts, axis=0))
        boxes[:, :2], boxes[:, 2:] = lo, hi
        return boxes

    # ---- the map API shared with AV1 --------------------------------------------------------------

    @property
    def num_lanes(self) -> int:
        return len(self.lane_ids)

    def row_of(self, lane_ids: np.ndarray | list[int] | int, *, strict: bool = True) -> np.ndarray:
        """Rows of lane ids (vectorised). Unknown ids raise KeyError, or give -1 if not strict."""
        return rows_of_ids(self.lane_ids, self._sorted_ids, lane_ids, strict=strict, where=self.name)

    def centerline(self, row: int) -> np.ndarray:
        """float64 [n, 3] centerline of lane row ``row`` (a view)."""
        return self.centerline_points[self.centerline_ptr[row] : self.centerline_ptr[row + 1]]

    def left_boundary(self, row: int) -> np.ndarray:
        return self.left_points[self.left_ptr[row] : self.left_ptr[row + 1]]

    def right_boundary(self, row: int) -> np.ndarray:
        return self.right_points[self.right_ptr[row] : self.right_ptr[row + 1]]

    def predecessors(self, row: int) -> np.ndarray:
        return self.predecessor_ids[self.predecessor_ptr[row] : self.predecessor_ptr[row + 1]]

    def successors(self, row: int) -> np.ndarray:
        return self.successor_ids[self.successor_ptr[row] : self.successor_ptr[row + 1]]

    def drivable_area(self, i: int) -> np.ndarray:
        """float64 [n + 1, 3] closed boundary ring of drivable area ``i`` (first vertex repeated, as av2)."""
        ring = self.drivable_points[self.drivable_ptr[i] : self.drivable_ptr[i + 1]]
        return np.concatenate([ring, ring[:1]])

    def crossing_edges(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The two edge polylines of pedestrian crossing ``i``."""
        return (self.edge1_points[self.edge1_ptr[i] : self.edge1_ptr[i + 1]],
                self.edge2_points[self.edge2_ptr[i] : self.edge2_ptr[i + 1]])

    def lane_rows_in_boxes(self, xy: np.ndarray, radius: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All (query_index, lane_row) pairs whose lane box overlaps the square of half-side
        ``radius`` around ``xy[q]``; int64 [M] each, sorted by query then row (JSON order)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.num_lanes <= BRUTE_FORCE_LANES:
            return query_all(self.bboxes, xy, radius)
        return self.index.query(xy, radius)

    def __repr__(self) -> str:
        return (f"Av2LogMap({self.name!r}, lanes={self.num_lanes}, drivable_areas={len(self.drivable_ids)}, "
                f"pedestrian_crossings={len(self.crossing_ids)})")
