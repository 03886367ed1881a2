"""The Argoverse 2 map archive (``log_map_archive_<id>.json``) parsed with Python's ``json``: the
reader that takes any document and names every defect.

The JSON holds three dicts keyed by the element id as a string: ``lane_segments`` (centerline,
left/right boundary, left/right lane mark type, left/right neighbour id or null, predecessors,
successors, is_intersection, lane_type), ``drivable_areas`` (``area_boundary``) and
``pedestrian_crossings`` (``edge1``, ``edge2``); every point is ``{"x", "y", "z"}``.
:func:`parse_json_map` checks a decoded document and fills an
:class:`~admbench.maps.argoverse2_map.Av2LogMap`; :func:`~admbench.maps.argoverse2_archive.read_av2_map`
calls it for whatever the fast reader (:mod:`admbench.maps.argoverse2_plain`) declines.

A lane without ``centerline`` (the lane segments of the AV2 sensor and lidar datasets' archives,
same schema otherwise) gets av2's, derived from its boundaries by the container.

Any structural problem (not an object, a missing key other than a lane's ``centerline``, a wrong
type, an unknown lane or mark type, an element whose ``id`` differs from its key, a polyline with
fewer than two points, a non-finite coordinate) is an :class:`~admbench.errors.AdmbenchError`
naming the file.
"""

from __future__ import annotations

from itertools import chain
from operator import itemgetter
from typing import Any, NoReturn

import numpy as np

from admbench.errors import AdmbenchError
from admbench.maps.argoverse2_map import LANE_MARK_TYPES, LANE_TYPES, Av2LogMap
from admbench.maps.lane_index import DEFAULT_CELL_SIZE

LANE_KEYS: tuple[str, ...] = (
    "id", "centerline", "left_lane_boundary", "right_lane_boundary", "left_lane_mark_type",
    "right_lane_mark_type", "left_neighbor_id", "right_neighbor_id", "predecessors", "successors",
    "is_intersection", "lane_type",
)
_XYZ = itemgetter("x", "y", "z")


def _csr(lengths: list[int]) -> np.ndarray:
    ptr = np.zeros(len(lengths) + 1, dtype=np.int64)
    np.cumsum(lengths, out=ptr[1:])
    return ptr


def parse_json_map(doc: Any, name: str, cell_size: float = DEFAULT_CELL_SIZE) -> Av2LogMap:
    """The map of a decoded archive ``doc`` (``json.loads`` of the file named ``name``), every
    defect an :class:`~admbench.errors.AdmbenchError` naming ``name`` (see the module docstring)."""
    return _Parser(name).parse(doc, cell_size)


class _Parser:
    """The checks of one document, each error naming the file and the element."""

    def __init__(self, name: str) -> None:
        self.name = name

    def parse(self, doc: Any, cell_size: float) -> Av2LogMap:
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

        a: dict[str, np.ndarray] = {}
        a["lane_ids"] = lane_ids = self._ids(lanes, "lane_segments")
        a["lane_types"] = self._vocab(lanes, "lane_type", LANE_TYPES)
        a["left_mark_types"] = self._vocab(lanes, "left_lane_mark_type", LANE_MARK_TYPES)
        a["right_mark_types"] = self._vocab(lanes, "right_lane_mark_type", LANE_MARK_TYPES)
        inter = [lane["is_intersection"] for lane in lanes]
        if not all(type(v) is bool for v in inter):
            self._fail(f"lane {lane_ids[[type(v) is not bool for v in inter].index(True)]}: "
                       "is_intersection is not true/false")
        a["is_intersections"] = np.array(inter, dtype=bool).reshape(-1)
        a["l_neighbors"] = self._optional_ids(lanes, "left_neighbor_id")
        a["r_neighbors"] = self._optional_ids(lanes, "right_neighbor_id")
        a["predecessor_ptr"], a["predecessor_ids"] = self._id_lists(lanes, "predecessors")
        a["successor_ptr"], a["successor_ids"] = self._id_lists(lanes, "successors")
        a["turn_directions"] = np.zeros(len(lanes), dtype=np.int8)
        a["traffic_controls"] = np.zeros(len(lanes), dtype=bool)

        a["drivable_ids"] = self._ids(areas, "drivable_areas")
        a["crossing_ids"] = self._ids(crossings, "pedestrian_crossings")
        # a lane without ``centerline`` (the sensor and lidar datasets' archives) gets av2's, from its
        # boundaries (the container's derive_centerlines)
        has_centre = np.array(["centerline" in lane for lane in lanes], dtype=bool).reshape(-1)
        groups = [
            ("centerline", [lane["centerline"] for lane in lanes if "centerline" in lane], "centred lane"),
            ("left_lane_boundary", [lane["left_lane_boundary"] for lane in lanes], "lane"),
            ("right_lane_boundary", [lane["right_lane_boundary"] for lane in lanes], "lane"),
            ("area_boundary", [self._key(d, "area_boundary", "drivable area") for d in areas], "drivable area"),
            ("edge1", [self._key(c, "edge1", "pedestrian crossing") for c in crossings], "pedestrian crossing"),
            ("edge2", [self._key(c, "edge2", "pedestrian crossing") for c in crossings], "pedestrian crossing"),
        ]
        ids = {"lane": lane_ids, "drivable area": a["drivable_ids"], "pedestrian crossing": a["crossing_ids"],
               "centred lane": lane_ids[has_centre]}
        (a["centerline_ptr"], a["centerline_points"]), (a["left_ptr"], a["left_points"]), \
            (a["right_ptr"], a["right_points"]), (a["drivable_ptr"], a["drivable_points"]), \
            (a["edge1_ptr"], a["edge1_points"]), (a["edge2_ptr"], a["edge2_points"]) = self._polylines(groups, ids)
        return Av2LogMap(self.name, a, cell_size, derive_centerlines=None if has_centre.all() else ~has_centre)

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
