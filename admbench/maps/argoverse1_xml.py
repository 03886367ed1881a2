"""Read an Argoverse 1 ``pruned_argoverse_*_vector_map.xml`` into flat arrays, fast and strictly.

argoverse-api builds an ElementTree and a Python object per node and lane (about 7 s for both
cities). Here a single expat pass only collects the raw attribute lists (expat still checks that
the file is well-formed XML), and every conversion and cross-check after that is a vectorised
NumPy step; the real Miami map (12,574 lanes, 13 MB) reads in well under a second.

Layout accepted (the official loader's rules, made explicit and checked):

- any root tag; its children are only ``node`` or ``way`` (anything else is an error, as in the
  official loader);
- ``<node id x y [height]/>``: ids unique; height is ignored (this project uses x, y only);
- ``<way lane_id>`` with children ``<tag k v/>`` (``k`` must be the first attribute, ``v`` the
  second) and ``<nd ref/>`` in centerline order; a way needs at least two ``nd``; every ``ref``
  names a node defined earlier in the file (the official loader resolves refs as it goes);
- exactly one of each required tag: ``has_traffic_control`` / ``is_intersection`` ("True" or
  "False"), ``turn_direction`` (NONE, LEFT, RIGHT), ``l_neighbor_id`` / ``r_neighbor_id``
  ("None" or a lane id); any number of ``predecessor`` / ``successor`` tags (lane ids, kept in file
  order; none means the official API's ``None``); other tag keys are ignored, as officially.
- lane ids are unique and non-negative (so -1 can mean "no neighbour").
"""

from __future__ import annotations

import xml.parsers.expat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from admbench.core.files import read_capped
from admbench.errors import AdmbenchError
from admbench.scene.limits import MAX_CITY_COORD, MAX_CITY_MAP_LANES

MAX_VECTOR_MAP_BYTES = 256 << 20
"""The largest vector-map XML read (the test pack's, with the official maps' lanes: 5.2 and 13.3 MB);
a larger file is refused by its size, before it is parsed."""

TURN_NAMES: tuple[str, ...] = ("NONE", "LEFT", "RIGHT")
"""turn_direction codes: index = the int8 code stored in the arrays."""

REQUIRED_TAGS: tuple[str, ...] = (
    "has_traffic_control",
    "turn_direction",
    "is_intersection",
    "l_neighbor_id",
    "r_neighbor_id",
)
_LIST_TAGS = ("predecessor", "successor")


@dataclass(frozen=True)
class XmlLanes:
    """The lanes of one vector-map file, in the file's way order (W lanes, P centerline points)."""

    lane_ids: np.ndarray  # int64 [W]
    centerline_ptr: np.ndarray  # int64 [W+1]
    centerline_points: np.ndarray  # float64 [P, 2]
    turn_directions: np.ndarray  # int8 [W], index into TURN_NAMES
    is_intersections: np.ndarray  # bool [W]
    traffic_controls: np.ndarray  # bool [W]
    l_neighbors: np.ndarray  # int64 [W], -1 = None
    r_neighbors: np.ndarray  # int64 [W], -1 = None
    predecessor_ptr: np.ndarray  # int64 [W+1]
    predecessor_ids: np.ndarray  # int64 [sum]
    successor_ptr: np.ndarray  # int64 [W+1]
    successor_ids: np.ndarray  # int64 [sum]
    num_nodes: int


class _Collector:
    """expat callbacks that only append raw attribute lists; checks happen afterwards, vectorised."""

    def __init__(self, parser: xml.parsers.expat.XMLParserType) -> None:
        self.parser = parser
        self.depth = 0
        self.in_way = False
        self.nodes: list[list[str]] = []
        self.ways: list[list[str]] = []
        self.way_nd_start: list[int] = []
        self.way_tag_start: list[int] = []
        self.way_nodes_before: list[int] = []
        self.nds: list[list[str]] = []
        self.tags: list[list[str]] = []

    def start(self, name: str, attrs: list[str]) -> None:
        depth = self.depth
        self.depth = depth + 1
        if depth == 2 and self.in_way:
            if name == "nd":
                self.nds.append(attrs)
            elif name == "tag":
                self.tags.append(attrs)
            else:
                self._fail(f"unexpected <{name}> inside a way (only <tag> and <nd>)")
        elif depth == 1:
            if name == "node":
                self.nodes.append(attrs)
            elif name == "way":
                self.in_way = True
                self.ways.append(attrs)
                self.way_nd_start.append(len(self.nds))
                self.way_tag_start.append(len(self.tags))
                self.way_nodes_before.append(len(self.nodes))
            else:
                self._fail(f"unknown element <{name}> under the root (only <node> and <way>)")
        # depth 0 is the root (any tag); deeper content and children of nodes are ignored, as officially.

    def end(self, name: str) -> None:
        self.depth -= 1
        if self.depth == 1:
            self.in_way = False

    def _fail(self, message: str) -> None:
        raise _XmlProblem(f"line {self.parser.CurrentLineNumber}: {message}")


class _XmlProblem(Exception):
    pass


def _attr(attrs: list[str], name: str) -> str | None:
    for i in range(0, len(attrs), 2):
        if attrs[i] == name:
            return attrs[i + 1]
    return None


def _to_int64(values: list[str], what: str) -> np.ndarray:
    """Python ``int()`` semantics (as the official loader), into int64, naming the first bad value."""
    try:
        return np.fromiter(map(int, values), dtype=np.int64, count=len(values))
    except (ValueError, OverflowError):
        for v in values:
            try:
                if not -(2**63) <= int(v) < 2**63:
                    raise OverflowError
            except (ValueError, OverflowError):
                raise _XmlProblem(f"{what} {v!r} is not an integer") from None
        raise  # pragma: no cover - unreachable


def _to_float64(values: list[str], what: str) -> np.ndarray:
    try:
        out = np.fromiter(map(float, values), dtype=np.float64, count=len(values))
    except ValueError:
        for v in values:
            try:
                float(v)
            except ValueError:
                raise _XmlProblem(f"{what} {v!r} is not a number") from None
        raise  # pragma: no cover - unreachable
    if not np.isfinite(out).all():
        bad = values[int(np.flatnonzero(~np.isfinite(out))[0])]
        raise _XmlProblem(f"{what} {bad!r} is not finite")
    return out


def _csr(way_of: np.ndarray, num_ways: int) -> np.ndarray:
    ptr = np.zeros(num_ways + 1, dtype=np.int64)
    np.cumsum(np.bincount(way_of, minlength=num_ways), out=ptr[1:])
    return ptr


def _bools(values: np.ndarray, lane_ids: np.ndarray, key: str) -> np.ndarray:
    true = values == "True"
    bad = ~true & (values != "False")
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _XmlProblem(f"lane {lane_ids[i]}: {key}={str(values[i])!r} (must be 'True' or 'False')")
    return true


def _neighbors(values: np.ndarray, lane_ids: np.ndarray, key: str) -> np.ndarray:
    none = values == "None"
    out = np.full(len(values), -1, dtype=np.int64)
    some = np.flatnonzero(~none)
    out[some] = _to_int64(values[some].tolist(), key)
    if (out[some] < 0).any():
        i = int(some[np.flatnonzero(out[some] < 0)[0]])
        raise _XmlProblem(f"lane {lane_ids[i]}: {key}={str(values[i])!r} is negative")
    return out


@dataclass
class RawColumns:
    """A vector map's attribute strings, in file order, before any conversion or check.
    ``*_problem`` is the first layout defect the expat pass saw in that kind of element (None:
    none), raised by the assembly at the point where it checks that kind, so the first error named
    is the first one the checks meet."""

    node_ids: list[str]
    node_xs: list[str]
    node_ys: list[str]
    lane_ids: list[str]
    way_nodes_before: list[int]  # nodes defined before each way
    nd_start: list[int]  # [W+1] offsets into nd_refs
    nd_refs: list[str]
    tag_start: list[int]  # [W+1] offsets into tag_keys / tag_vals
    tag_keys: list[str]
    tag_vals: list[str]
    node_problem: str | None = None
    lane_problem: str | None = None
    nd_problem: int | None = None  # index of the first <nd> whose first attribute is not ref
    tag_problem: int | None = None  # index of the first <tag> without k then v


def _columns(col: _Collector) -> RawColumns:
    """The expat collector's attribute lists as columns, noting (not raising) layout defects."""
    nodes = col.nodes
    node_problem = None
    if all(len(a) >= 6 and a[0] == "id" and a[2] == "x" and a[4] == "y" for a in nodes):
        ids_s, xs_s, ys_s = [a[1] for a in nodes], [a[3] for a in nodes], [a[5] for a in nodes]
    else:  # attributes in another order: look them up by name
        ids_s, xs_s, ys_s = [], [], []
        for a in nodes:
            vals = [_attr(a, k) for k in ("id", "x", "y")]
            if None in vals:
                node_problem = f"node {_attr(a, 'id')!r} lacks attribute(s) id, x or y"
                break
            ids_s.append(vals[0])
            xs_s.append(vals[1])
            ys_s.append(vals[2])
    lane_s = [_attr(a, "lane_id") for a in col.ways]
    lane_problem = None
    if None in lane_s:
        lane_problem = f"way number {lane_s.index(None) + 1} has no lane_id attribute"
    nd_bad = next((i for i, a in enumerate(col.nds) if not a or a[0] != "ref"), None)
    tag_bad = next((i for i, a in enumerate(col.tags) if len(a) < 4 or a[0] != "k" or a[2] != "v"), None)
    return RawColumns(
        node_ids=ids_s, node_xs=xs_s, node_ys=ys_s,
        lane_ids=lane_s,  # type: ignore[arg-type]
        way_nodes_before=col.way_nodes_before,
        nd_start=col.way_nd_start + [len(col.nds)],
        nd_refs=[a[1] for a in col.nds] if nd_bad is None else [],
        tag_start=col.way_tag_start + [len(col.tags)],
        tag_keys=[a[1] for a in col.tags] if tag_bad is None else [],
        tag_vals=[a[3] for a in col.tags] if tag_bad is None else [],
        node_problem=node_problem, lane_problem=lane_problem, nd_problem=nd_bad, tag_problem=tag_bad,
    )


def _read(path: Path) -> bytes:
    """The file's bytes, refused by its size first (:data:`MAX_VECTOR_MAP_BYTES`)."""
    return read_capped(path, MAX_VECTOR_MAP_BYTES, "a city vector map", missing="vector map file not found")


def _collect(path: Path, data: bytes) -> RawColumns:
    parser = xml.parsers.expat.ParserCreate()
    parser.ordered_attributes = True
    col = _Collector(parser)
    parser.StartElementHandler = col.start
    parser.EndElementHandler = col.end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise AdmbenchError(f"malformed XML: {xml.parsers.expat.ErrorString(exc.code)} "
                            f"at line {exc.lineno}, column {exc.offset}", path) from None
    except _XmlProblem as exc:
        raise AdmbenchError(f"invalid vector map: {exc}", path) from None
    return _columns(col)


def read_vector_map(path: str | Path) -> XmlLanes:
    """Parse and validate one vector-map XML file; any problem raises AdmbenchError naming the file."""
    path = Path(path)
    raw = _collect(path, _read(path))
    try:
        return _assemble(raw)
    except _XmlProblem as exc:
        raise AdmbenchError(f"invalid vector map: {exc}", path) from None


def _assemble(col: RawColumns) -> XmlLanes:
    if not col.lane_ids:
        raise _XmlProblem("the map has no <way> (lane) elements")

    # ---- nodes -------------------------------------------------------------------------------
    if col.node_problem is not None:
        raise _XmlProblem(col.node_problem)
    ids_s, xs_s, ys_s = col.node_ids, col.node_xs, col.node_ys
    node_ids = _to_int64(ids_s, "node id")
    node_xy = np.stack([_to_float64(xs_s, "node x"), _to_float64(ys_s, "node y")], axis=1)
    if node_xy.size and max(-node_xy.min(), node_xy.max()) > MAX_CITY_COORD:  # the lane grid spans them all
        i = int(np.flatnonzero((np.abs(node_xy) > MAX_CITY_COORD).any(axis=1))[0])
        raise _XmlProblem(f"node {ids_s[i]} at ({xs_s[i]}, {ys_s[i]}) lies outside the city frame "
                          f"(|x|, |y| <= {MAX_CITY_COORD:.0f} m)")
    order = np.argsort(node_ids, kind="stable")
    sorted_ids = node_ids[order]
    dup = np.flatnonzero(sorted_ids[1:] == sorted_ids[:-1])
    if len(dup):
        raise _XmlProblem(f"node id {sorted_ids[dup[0]]} is defined twice")

    # ---- ways: lane ids ----------------------------------------------------------------------
    if col.lane_problem is not None:
        raise _XmlProblem(col.lane_problem)
    if len(col.lane_ids) > MAX_CITY_MAP_LANES:
        raise _XmlProblem(f"{len(col.lane_ids)} lanes, more than a city map holds ({MAX_CITY_MAP_LANES})")
    lane_ids = _to_int64(col.lane_ids, "lane_id")
    if (lane_ids < 0).any():
        raise _XmlProblem(f"lane_id {lane_ids[lane_ids < 0][0]} is negative")
    srt = np.sort(lane_ids)
    dup = np.flatnonzero(srt[1:] == srt[:-1])
    if len(dup):
        raise _XmlProblem(f"lane_id {srt[dup[0]]} appears in two ways")
    num_ways = len(lane_ids)

    # ---- ways: centerline node refs ----------------------------------------------------------
    nd_start = np.asarray(col.nd_start, dtype=np.int64)
    nd_count = np.diff(nd_start)
    short = np.flatnonzero(nd_count < 2)
    if len(short):
        raise _XmlProblem(f"lane {lane_ids[short[0]]} has {nd_count[short[0]]} <nd> (needs at least 2)")
    if col.nd_problem is not None:
        way = int(np.searchsorted(nd_start, col.nd_problem, side="right") - 1)
        raise _XmlProblem(f"lane {lane_ids[way]}: an <nd> whose first attribute is not 'ref'")
    refs = _to_int64(col.nd_refs, "nd ref")
    nd_way = np.repeat(np.arange(num_ways), nd_count)
    pos = np.minimum(np.searchsorted(sorted_ids, refs), len(sorted_ids) - 1) if len(sorted_ids) else None
    if pos is None:
        raise _XmlProblem("the map has ways but no <node> elements")
    found = sorted_ids[pos] == refs
    node_index = order[pos]  # definition order of the referenced node
    before = np.asarray(col.way_nodes_before, dtype=np.int64)[nd_way]
    ok = found & (node_index < before)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        where = "is not defined" if not found[i] else "is defined after the way that uses it"
        raise _XmlProblem(f"lane {lane_ids[nd_way[i]]}: node {refs[i]} {where}")
    points = node_xy[node_index]

    # ---- ways: tags ----------------------------------------------------------------------------
    tag_start = np.asarray(col.tag_start, dtype=np.int64)
    if col.tag_problem is not None:
        way = int(np.searchsorted(tag_start, col.tag_problem, side="right") - 1)
        raise _XmlProblem(f"lane {lane_ids[way]}: a <tag> without attributes k then v")
    keys = np.array(col.tag_keys, dtype=str)
    vals = np.array(col.tag_vals, dtype=str)
    tag_way = np.repeat(np.arange(num_ways), np.diff(tag_start))

    unique: dict[str, np.ndarray] = {}
    for key in REQUIRED_TAGS:
        sel = np.flatnonzero(keys == key)
        counts = np.bincount(tag_way[sel], minlength=num_ways)
        wrong = np.flatnonzero(counts != 1)
        if len(wrong):
            w = wrong[0]
            what = "lacks the required tag" if counts[w] == 0 else "has more than one tag"
            raise _XmlProblem(f"lane {lane_ids[w]} {what} {key!r}")
        unique[key] = vals[sel]  # one per way, in way order

    turn_s = unique["turn_direction"]
    turns = np.full(num_ways, -1, dtype=np.int8)
    for code, name in enumerate(TURN_NAMES):
        turns[turn_s == name] = code
    if (turns < 0).any():
        i = int(np.flatnonzero(turns < 0)[0])
        raise _XmlProblem(f"lane {lane_ids[i]}: turn_direction={str(turn_s[i])!r} (must be NONE, LEFT or RIGHT)")

    lists = {}
    for key in _LIST_TAGS:
        sel = np.flatnonzero(keys == key)
        ids = _to_int64(vals[sel].tolist(), key)
        if (ids < 0).any():
            w = tag_way[sel][np.flatnonzero(ids < 0)[0]]
            raise _XmlProblem(f"lane {lane_ids[w]}: {key} {ids[ids < 0][0]} is negative")
        lists[key] = (_csr(tag_way[sel], num_ways), ids)

    return XmlLanes(
        lane_ids=lane_ids,
        centerline_ptr=nd_start - nd_start[0],
        centerline_points=points,
        turn_directions=turns,
        is_intersections=_bools(unique["is_intersection"], lane_ids, "is_intersection"),
        traffic_controls=_bools(unique["has_traffic_control"], lane_ids, "has_traffic_control"),
        l_neighbors=_neighbors(unique["l_neighbor_id"], lane_ids, "l_neighbor_id"),
        r_neighbors=_neighbors(unique["r_neighbor_id"], lane_ids, "r_neighbor_id"),
        predecessor_ptr=lists["predecessor"][0],
        predecessor_ids=lists["predecessor"][1],
        successor_ptr=lists["successor"][0],
        successor_ids=lists["successor"][1],
        num_nodes=len(node_ids),
    )
