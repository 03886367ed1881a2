"""An Argoverse 2 scenario map (``log_map_archive_<id>.json``) as flat arrays, behind the AV1 map API.

AV2 ships one small vector map per scenario (the lanes within ~100 m of the AV's drive), not one
per city. The JSON holds three dicts keyed by the element id as a string: ``lane_segments``
(centerline, left/right boundary, left/right lane mark type, left/right neighbour id or null,
predecessors, successors, is_intersection, lane_type), ``drivable_areas`` (``area_boundary``) and
``pedestrian_crossings`` (``edge1``, ``edge2``); every point is ``{"x", "y", "z"}``.

:class:`Av2LogMap` answers the same questions as :class:`~admbench.maps.hdmap.CityMap`, so the
HiVT framing (:func:`admbench.scene.frames.build_scene`) runs on it unchanged: ``lane_ids``,
``centerline_ptr`` / ``centerline_points``, ``is_intersections``, ``turn_directions``,
``traffic_controls`` and the box query ``lane_rows_in_boxes``. AV2 lanes have no turn direction
and no traffic-control flag (the attributes do not exist in the format), so those two arrays are
NONE / False for every lane, and AV2's own attributes (lane type, mark types, boundaries,
crossings) are kept beside them.

Readings taken (docs/hdmap.md):

* **Centerline: the JSON's ``centerline``**, not ``ArgoverseStaticMap.get_lane_segment_centerline``
  (which re-derives one from the two boundaries with ``compute_midpoint_line``, 10 points). The
  AV2 anchors read the JSON's: QCNet's ``ArgoverseV2Dataset.process`` builds
  ``centerlines = {lane_segment['id']: Polyline.from_json_data(lane_segment['centerline'])}`` and
  its lane features use those polylines; HiVT's AV2 ports follow QCNet. The JSON's z is 0 in the
  real files (the boundaries carry the height), so only x, y are used for framing.
* **Lanes without a centerline** (the lane segments of the AV2 sensor and lidar datasets' archives,
  same schema otherwise) get av2's: ``ArgoverseStaticMap`` never reads the key, and its
  ``get_lane_segment_centerline`` derives one from the boundaries (10 points,
  :mod:`admbench.maps.av2_centerline`). ``read_av2_map(..., centerline="av2")`` (``convert
  --centerline av2``) uses av2's for every lane, for models built on av2's map API; on the real
  maps it differs from the JSON's (median 7 mm, up to 0.56 m).
* **Box query**: a lane's box is the min/max over its centerline and both boundaries; a lane is
  returned for a query point when that box overlaps the square ``[x - r, x + r] x [y - r, y + r]``
  (touching counts), by the same exact grid index as AV1's halluc-bbox query. This is a
  superset of ``av2``'s ``get_nearby_lane_segments`` (any boundary waypoint within L-inf radius
  ``r``), which the tests check; rows come back in JSON order, the order ``av2`` iterates lanes.
* Drivable-area polygons are kept as listed (``av2`` appends the first vertex again to close the
  ring; :meth:`Av2LogMap.drivable_area` does the same).

Any structural problem (not JSON, a missing key other than a lane's ``centerline``, a wrong type, an unknown lane or mark type, an
element whose ``id`` differs from its key, a polyline with fewer than two points, a non-finite
coordinate) is an :class:`~admbench.errors.AdmbenchError` naming the file.
"""

from __future__ import annotations

import json
from itertools import chain
from operator import itemgetter
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from admbench.core.files import read_capped
from admbench.errors import AdmbenchError
from admbench.maps.lane_index import DEFAULT_CELL_SIZE, LaneBoxIndex, query_all, rows_of_ids
from admbench.scene.limits import MAX_AV2_MAP_LANES, MAX_CITY_COORD

LANE_TYPES: tuple[str, ...] = ("VEHICLE", "BIKE", "BUS")  # av2.map.lane_segment.LaneType
LANE_MARK_TYPES: tuple[str, ...] = (  # av2.map.lane_segment.LaneMarkType, declaration order
    "DASH_SOLID_YELLOW", "DASH_SOLID_WHITE", "DASHED_WHITE", "DASHED_YELLOW", "DOUBLE_SOLID_YELLOW",
    "DOUBLE_SOLID_WHITE", "DOUBLE_DASH_YELLOW", "DOUBLE_DASH_WHITE", "SOLID_YELLOW", "SOLID_WHITE",
    "SOLID_DASH_WHITE", "SOLID_DASH_YELLOW", "SOLID_BLUE", "NONE", "UNKNOWN",
)
LANE_KEYS: tuple[str, ...] = (
    "id", "centerline", "left_lane_boundary", "right_lane_boundary", "left_lane_mark_type",
    "right_lane_mark_type", "left_neighbor_id", "right_neighbor_id", "predecessors", "successors",
    "is_intersection", "lane_type",
)
_XYZ = itemgetter("x", "y", "z")
MAX_MAP_BYTES = 32 << 20
"""The largest map archive read (real ones hold 94-185 KB): a larger file is refused by its size,
before a byte is parsed."""
BRUTE_FORCE_LANES = 1024
"""Up to this many lanes the box query tests every lane (a scenario map has a few hundred): the same
pairs as the grid index, without the cost of building one per scenario."""


def map_archive_name(scenario_id: str) -> str:
    """The official file name of a scenario's map."""
    return f"log_map_archive_{scenario_id}.json"


def _csr(lengths: list[int]) -> np.ndarray:
    ptr = np.zeros(len(lengths) + 1, dtype=np.int64)
    np.cumsum(lengths, out=ptr[1:])
    return ptr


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
    """

    def __init__(self, doc: Any, name: str, cell_size: float = DEFAULT_CELL_SIZE) -> None:
        self.name = name
        if not isinstance(doc, dict):
            self._fail("expected a JSON object with lane_segments, drivable_areas, pedestrian_crossings")
        missing = [k for k in ("lane_segments", "drivable_areas", "pedestrian_crossings") if k not in doc]
        if missing:
            self._fail(f"missing key(s) {', '.join(missing)}")
        lanes = self._elements(doc, "lane_segments")
        areas = self._elements(doc, "drivable_areas")
        crossings = self._elements(doc, "pedestrian_crossings")
        for i, lane in enumerate(lanes):
            absent = [k for k in LANE_KEYS if k not in lane and k != "centerline"]
            if absent:
                self._fail(f"lane_segments[{i}] (id {lane.get('id')!r}) lacks {', '.join(absent)}")

        self.lane_ids = self._ids(lanes, "lane_segments")
        self.lane_types = self._vocab(lanes, "lane_type", LANE_TYPES)
        self.left_mark_types = self._vocab(lanes, "left_lane_mark_type", LANE_MARK_TYPES)
        self.right_mark_types = self._vocab(lanes, "right_lane_mark_type", LANE_MARK_TYPES)
        inter = [lane["is_intersection"] for lane in lanes]
        if not all(type(v) is bool for v in inter):
            self._fail(f"lane {self.lane_ids[[type(v) is not bool for v in inter].index(True)]}: "
                       "is_intersection is not true/false")
        self.is_intersections = np.array(inter, dtype=bool).reshape(-1)
        self.l_neighbors = self._optional_ids(lanes, "left_neighbor_id")
        self.r_neighbors = self._optional_ids(lanes, "right_neighbor_id")
        self.predecessor_ptr, self.predecessor_ids = self._id_lists(lanes, "predecessors")
        self.successor_ptr, self.successor_ids = self._id_lists(lanes, "successors")
        num = len(lanes)
        self.turn_directions = np.zeros(num, dtype=np.int8)
        self.traffic_controls = np.zeros(num, dtype=bool)

        self.drivable_ids = self._ids(areas, "drivable_areas")
        self.crossing_ids = self._ids(crossings, "pedestrian_crossings")
        # a lane without ``centerline`` (the sensor and lidar datasets' archives) gets av2's, from its
        # boundaries (set_centerlines below)
        has_centre = np.array(["centerline" in lane for lane in lanes], dtype=bool).reshape(-1)
        groups = [
            ("centerline", [lane["centerline"] for lane in lanes if "centerline" in lane], "lane"),
            ("left_lane_boundary", [lane["left_lane_boundary"] for lane in lanes], "lane"),
            ("right_lane_boundary", [lane["right_lane_boundary"] for lane in lanes], "lane"),
            ("area_boundary", [self._key(a, "area_boundary", "drivable area") for a in areas], "drivable area"),
            ("edge1", [self._key(c, "edge1", "pedestrian crossing") for c in crossings], "pedestrian crossing"),
            ("edge2", [self._key(c, "edge2", "pedestrian crossing") for c in crossings], "pedestrian crossing"),
        ]
        ids = {"lane": self.lane_ids, "drivable area": self.drivable_ids, "pedestrian crossing": self.crossing_ids,
               "centred lane": self.lane_ids[has_centre]}
        groups[0] = (*groups[0][:2], "centred lane")
        (self.centerline_ptr, self.centerline_points), (self.left_ptr, self.left_points), \
            (self.right_ptr, self.right_points), (self.drivable_ptr, self.drivable_points), \
            (self.edge1_ptr, self.edge1_points), (self.edge2_ptr, self.edge2_points) = self._polylines(groups, ids)
        if not has_centre.all():
            self._splice_av2_centerlines(~has_centre)

        self._finish(cell_size)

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

    @classmethod
    def from_arrays(cls, name: str, arrays: dict[str, np.ndarray], cell_size: float = DEFAULT_CELL_SIZE) -> Av2LogMap:
        """The map from its checked arrays (the attributes listed in the class docstring, less
        ``bboxes``), as :func:`~admbench.maps.argoverse2_plain.read_plain_map` builds them."""
        self = cls.__new__(cls)
        self.name = name
        for key, value in arrays.items():
            setattr(self, key, value)
        self._finish(cell_size)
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

    # ---- parsing helpers (each error names the file and the element) --------------------------

    def _fail(self, message: str) -> NoReturn:
        raise AdmbenchError(message, self.name)

    def _key(self, element: dict, key: str, what: str) -> Any:
        if key not in element:
            self._fail(f"{what} {element.get('id')!r} lacks {key}")
        return element[key]

    def _elements(self, doc: dict, key: str) -> list[dict]:
        table = doc[key]
        if not isinstance(table, dict):
            self._fail(f"{key} is not an object keyed by id")
        elements = list(table.values())
        for k, v in table.items():
            if not isinstance(v, dict):
                self._fail(f"{key}[{k!r}] is not an object")
            if str(v.get("id")) != k:
                self._fail(f"{key}[{k!r}] has id {v.get('id')!r} (ids that do not match)")
        return elements

    def _ids(self, elements: list[dict], key: str) -> np.ndarray:
        ids = [e["id"] for e in elements]
        if not all(type(i) is int and 0 <= i < 2**63 for i in ids):
            bad = next(i for i in ids if not (type(i) is int and 0 <= i < 2**63))
            self._fail(f"{key}: id {bad!r} is not a non-negative integer")
        return np.array(ids, dtype=np.int64).reshape(-1)

    def _vocab(self, lanes: list[dict], key: str, vocabulary: tuple[str, ...]) -> np.ndarray:
        lookup = {w: i for i, w in enumerate(vocabulary)}
        codes = [lookup.get(lane[key], -1) if isinstance(lane[key], str) else -1 for lane in lanes]
        if -1 in codes:
            i = codes.index(-1)
            self._fail(f"lane {lanes[i]['id']}: unknown {key} {lanes[i][key]!r} (expected one of {', '.join(vocabulary)})")
        return np.array(codes, dtype=np.int8).reshape(-1)

    def _optional_ids(self, lanes: list[dict], key: str) -> np.ndarray:
        values = [lane[key] for lane in lanes]
        ok = [v is None or (type(v) is int and v >= 0) for v in values]
        if not all(ok):
            i = ok.index(False)
            self._fail(f"lane {lanes[i]['id']}: {key} {values[i]!r} is neither null nor a lane id")
        return np.array([-1 if v is None else v for v in values], dtype=np.int64).reshape(-1)

    def _id_lists(self, lanes: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
        lists = [lane[key] for lane in lanes]
        for lane, ids in zip(lanes, lists):
            if not isinstance(ids, list) or not all(type(i) is int and i >= 0 for i in ids):
                self._fail(f"lane {lane['id']}: {key} is not a list of lane ids")
        return _csr([len(v) for v in lists]), np.array(list(chain.from_iterable(lists)), dtype=np.int64)

    def _polylines(self, groups: list, ids: dict[str, np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        """All polylines' points in one vectorised conversion, split back into one CSR per group."""
        lengths: list[list[int]] = []
        for key, lines, what in groups:
            lens = [len(p) if isinstance(p, list) else -1 for p in lines]
            short = [n < 2 for n in lens]
            if any(short):
                i = short.index(True)
                got = "not a list" if lens[i] < 0 else f"{lens[i]} point(s)"
                self._fail(f"{what} {ids[what][i]}: {key} has {got}, a polyline needs at least 2")
            lengths.append(lens)
        flat = list(chain.from_iterable(chain.from_iterable(lines for _, lines, _ in groups)))
        try:
            # one flat float stream (about twice as fast as np.array over a list of tuples)
            xyz = np.fromiter(chain.from_iterable(map(_XYZ, flat)), dtype=np.float64, count=3 * len(flat)).reshape(-1, 3)
        except (KeyError, TypeError, ValueError):
            self._bad_point(groups, ids)
        if not np.isfinite(xyz).all():
            self._bad_point(groups, ids)
        out, start = [], 0
        for lens in lengths:
            ptr = _csr(lens)
            out.append((ptr, xyz[start : start + int(ptr[-1])]))
            start += int(ptr[-1])
        return out

    def _bad_point(self, groups: list, ids: dict[str, np.ndarray]) -> NoReturn:
        """Find and name the first malformed point (error path only)."""
        for key, lines, what in groups:
            for i, line in enumerate(lines):
                for j, p in enumerate(line):
                    try:
                        ok = isinstance(p, dict) and all(
                            type(p[c]) in (int, float) and np.isfinite(p[c]) for c in "xyz")
                    except KeyError:
                        ok = False
                    if not ok:
                        self._fail(f"{what} {ids[what][i]}: {key} point {j} is not {{x, y, z}} finite numbers: {p!r}")
        self._fail("a point is not {x, y, z} finite numbers")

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
        """float64 [n, 3] JSON centerline of lane row ``row`` (a view)."""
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


CENTERLINES = ("json", "av2")


def read_av2_map(path: str | Path, *, scenario_id: str | None = None,
                 cell_size: float = DEFAULT_CELL_SIZE, centerline: str = "json") -> Av2LogMap:
    """Read ``log_map_archive_<id>.json``; with ``scenario_id``, the name must carry that id. The file
    must be a regular file of at most :data:`MAX_MAP_BYTES` (a symbolic link is refused unopened), and
    hold at most :data:`~admbench.scene.limits.MAX_AV2_MAP_LANES` lanes. ``centerline``: ``json`` the
    archive's own (av2's for a lane without one), ``av2`` av2's for every lane (see the module docstring)."""
    if centerline not in CENTERLINES:
        raise AdmbenchError(f"unknown centerline source {centerline!r} (expected one of {', '.join(CENTERLINES)})")
    amap = _read(Path(path), scenario_id, cell_size)
    return amap.use_av2_centerlines() if centerline == "av2" else amap


def _read(path: Path, scenario_id: str | None, cell_size: float) -> Av2LogMap:
    path = Path(path)
    if scenario_id is not None and path.name != map_archive_name(scenario_id):
        raise AdmbenchError(f"map file name does not match scenario {scenario_id} "
                            f"(expected {map_archive_name(scenario_id)})", path)
    data = read_capped(path, MAX_MAP_BYTES, "an AV2 map archive", follow_links=False, missing="map file not found")
    from admbench.maps.argoverse2_plain import read_plain_map

    out = read_plain_map(data, str(path), cell_size)
    if out is None:
        try:  # anything the fast reader does not take: Python's json, whose checks name every defect
            doc = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise AdmbenchError(f"not valid JSON ({exc})", path) from None
        except RecursionError:
            raise AdmbenchError("nested too deeply to read (arrays or objects inside one another past the JSON "
                                "reader's limit)", path) from None
        out = Av2LogMap(doc, str(path), cell_size)
    if out.num_lanes > MAX_AV2_MAP_LANES:
        raise AdmbenchError(f"{out.num_lanes} lane segments, more than a scenario map holds ({MAX_AV2_MAP_LANES})",
                            path)
    boxes = out.bboxes  # a lane's box spans its centerline and boundaries; the lane grid spans the boxes
    if boxes.size and max(-boxes.min(), boxes.max()) > MAX_CITY_COORD:
        lane = int(np.flatnonzero((np.abs(boxes) > MAX_CITY_COORD).any(axis=1))[0])
        raise AdmbenchError(f"lane {out.lane_ids[lane]}: a point lies outside the city frame "
                            f"(|x|, |y| <= {MAX_CITY_COORD:.0f} m)", path)
    return out
