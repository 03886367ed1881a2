"""The fast reader of an Argoverse 2 map archive as the official files are written, with no Python
object per point.

Python's ``json`` builds a dict for each of a map's few thousand ``{"x", "y", "z"}`` points and
:func:`~admbench.maps.argoverse2_json.parse_json_map` then walks them: about 11 ms of a 28 ms scene
conversion. Here ``msgspec`` decodes the document into typed records whose polylines stay
undecoded byte spans (``msgspec.Raw``, checked to be valid JSON), and all spans' numbers become
one float64 array in one pass:

* the spans are joined and their number characters deleted; what is left must be exactly the text
  of ``[{"x": , "y": , "z": }, ...]`` with one object per point, as ``json.dumps`` writes it (the
  official archives, the synthetic city). Since every span is valid JSON, each deleted run was then
  a JSON number in the place of ``x``, ``y`` or ``z``, in that order;
* the structural characters are turned into blanks (keeping the commas), which leaves a flat JSON
  array of those numbers, decoded in one call.

Every other check of :func:`~admbench.maps.argoverse2_json.parse_json_map` is made on the records
(types, ids that match their keys, non-negative ids, known lane and mark types, at least two
points per polyline, finite coordinates). A document that fails any of them, or is formatted in
another way, is not an error here: :func:`read_plain_map` returns None and the caller parses it
with ``json`` and :func:`~admbench.maps.argoverse2_json.parse_json_map`, which accept the same files,
give the same arrays (tests/test_av2_map_plain.py compares both readers) and name each defect. Both
fill the same container, :class:`~admbench.maps.argoverse2_map.Av2LogMap`.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import chain

import msgspec
import numpy as np

from admbench.maps.argoverse2_map import LANE_MARK_TYPES, LANE_TYPES, Av2LogMap

_POINT = b'{"x": , "y": , "z": }'
_NUMBER_CHARS = b"0123456789.eE+-"
_TO_BLANK = bytes.maketrans(b'[]{}":xyz', b" " * 9)  # keeps digits, signs, '.', 'e', and the commas
_LANE_CODES = {w: i for i, w in enumerate(LANE_TYPES)}
_MARK_CODES = {w: i for i, w in enumerate(LANE_MARK_TYPES)}


class _Lane(msgspec.Struct):
    id: int
    centerline: msgspec.Raw
    left_lane_boundary: msgspec.Raw
    right_lane_boundary: msgspec.Raw
    left_lane_mark_type: str
    right_lane_mark_type: str
    left_neighbor_id: int | None
    right_neighbor_id: int | None
    predecessors: list[int]
    successors: list[int]
    is_intersection: bool
    lane_type: str


class _Area(msgspec.Struct):
    id: int
    area_boundary: msgspec.Raw


class _Crossing(msgspec.Struct):
    id: int
    edge1: msgspec.Raw
    edge2: msgspec.Raw


class _Document(msgspec.Struct):
    lane_segments: dict[str, _Lane]
    drivable_areas: dict[str, _Area]
    pedestrian_crossings: dict[str, _Crossing]


_DECODER = msgspec.json.Decoder(_Document)
_NUMBERS = msgspec.json.Decoder()


class _NotPlain(Exception):
    """The document is not one this reader takes (the caller falls back to ``json``)."""


def _ids(table: dict) -> np.ndarray:
    ids = [e.id for e in table.values()]
    if any(str(i) != k for i, k in zip(ids, table)):
        raise _NotPlain
    arr = np.array(ids, dtype=np.int64).reshape(-1)  # OverflowError past int64
    if arr.size and arr.min() < 0:
        raise _NotPlain
    return arr


def _codes(words: list[str], lookup: dict[str, int]) -> np.ndarray:
    codes = [lookup.get(w, -1) for w in words]
    if -1 in codes:
        raise _NotPlain
    return np.array(codes, dtype=np.int8).reshape(-1)


def _neighbours(values: list[int | None]) -> np.ndarray:
    if any(v is not None and v < 0 for v in values):
        raise _NotPlain
    return np.array([-1 if v is None else v for v in values], dtype=np.int64).reshape(-1)


def _id_lists(lists: list[list[int]]) -> tuple[np.ndarray, np.ndarray]:
    ptr = np.zeros(len(lists) + 1, dtype=np.int64)
    np.cumsum([len(v) for v in lists], out=ptr[1:])
    flat = np.array(list(chain.from_iterable(lists)), dtype=np.int64)
    if flat.size and flat.min() < 0:
        raise _NotPlain
    return ptr, flat


@lru_cache(maxsize=1024)
def _plain_span(points: int) -> bytes:
    """The text of a plain polyline span of ``points`` points with its numbers deleted (a map has
    a few thousand spans of a few dozen distinct lengths: built once per length)."""
    return b"[" + b", ".join([_POINT] * points) + b"]"


def _polylines(spans: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """Point counts [S] and float64 points [P, 3] of polyline spans in the plain format (see the
    module docstring)."""
    counts = [s.count(b"{") for s in spans]
    joined = b",".join(spans)
    expected = b",".join(map(_plain_span, counts))
    if min(counts, default=2) < 2 or joined.translate(None, _NUMBER_CHARS) != expected:
        raise _NotPlain
    values = _NUMBERS.decode(b"[" + joined.translate(_TO_BLANK) + b"]")
    xyz = np.array(values, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(xyz).all():
        raise _NotPlain
    return np.array(counts, dtype=np.int64), xyz


def read_plain_map(data: bytes, name: str, cell_size: float) -> Av2LogMap | None:
    """The map of a plainly formatted archive's bytes, or None where this reader does not take the
    document (then parse it with ``json`` and :func:`~admbench.maps.argoverse2_json.parse_json_map`:
    same result, named errors)."""
    try:
        doc = _DECODER.decode(data)
        lanes = list(doc.lane_segments.values())
        areas = list(doc.drivable_areas.values())
        crossings = list(doc.pedestrian_crossings.values())
        arrays = {
            "lane_ids": _ids(doc.lane_segments),
            "lane_types": _codes([la.lane_type for la in lanes], _LANE_CODES),
            "left_mark_types": _codes([la.left_lane_mark_type for la in lanes], _MARK_CODES),
            "right_mark_types": _codes([la.right_lane_mark_type for la in lanes], _MARK_CODES),
            "is_intersections": np.array([la.is_intersection for la in lanes], dtype=bool).reshape(-1),
            "l_neighbors": _neighbours([la.left_neighbor_id for la in lanes]),
            "r_neighbors": _neighbours([la.right_neighbor_id for la in lanes]),
            "turn_directions": np.zeros(len(lanes), dtype=np.int8),
            "traffic_controls": np.zeros(len(lanes), dtype=bool),
            "drivable_ids": _ids(doc.drivable_areas),
            "crossing_ids": _ids(doc.pedestrian_crossings),
        }
        arrays["predecessor_ptr"], arrays["predecessor_ids"] = _id_lists([la.predecessors for la in lanes])
        arrays["successor_ptr"], arrays["successor_ids"] = _id_lists([la.successors for la in lanes])
        groups = {
            "centerline": [la.centerline for la in lanes],
            "left": [la.left_lane_boundary for la in lanes],
            "right": [la.right_lane_boundary for la in lanes],
            "drivable": [a.area_boundary for a in areas],
            "edge1": [c.edge1 for c in crossings],
            "edge2": [c.edge2 for c in crossings],
        }
        counts, xyz = _polylines([bytes(raw) for raw in chain.from_iterable(groups.values())])
    except (_NotPlain, msgspec.MsgspecError, OverflowError, ValueError, TypeError):
        return None
    start = 0
    for key, raws in groups.items():
        ptr = np.zeros(len(raws) + 1, dtype=np.int64)
        np.cumsum(counts[start:start + len(raws)], out=ptr[1:])
        first = int(counts[:start].sum())
        arrays[f"{key}_ptr"], arrays[f"{key}_points"] = ptr, xyz[first:first + int(ptr[-1])]
        start += len(raws)
    return Av2LogMap(name, arrays, cell_size)
