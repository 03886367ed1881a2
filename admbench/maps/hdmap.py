"""The Argoverse 1 HD map, read without argoverse-api: lanes, lane box query, drivable area.

A map directory holds six files per city (see :func:`map_filenames`). :class:`HDMap` opens a
directory and loads a city on first use; :class:`CityMap` holds one city as flat arrays in the
order of the halluc bbox table (row ``i`` is lane ``json[str(i)]``), because that is the order in
which the official ``get_lane_ids_in_xy_bbox`` returns lanes, and so the order HiVT's lane
features follow.

Semantics follow argoverse-api v1.1 (map_api.py, manhattan_search.py, vector_map_loader.py) where
it defines them; every file is checked on load and any problem raises
:class:`~admbench.errors.AdmbenchError` naming the file. See docs/hdmap.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from admbench.errors import AdmbenchError
from admbench.maps.argoverse1_xml import TURN_NAMES, XmlLanes, read_vector_map
from admbench.maps.lane_index import DEFAULT_CELL_SIZE, LaneBoxIndex, rows_of_ids
from admbench.maps.map_files import (
    load_npy,
    npy_header,
    read_table_index,
)
from admbench.scene.limits import MAX_CITY_COORD

CITY_IDS: dict[str, int] = {"PIT": 10314, "MIA": 10316}
TURN_NONE, TURN_LEFT, TURN_RIGHT = 0, 1, 2
# the largest map files read, checked by their size before a byte is read (the test pack's, with the
# official maps' extent: rasters 6.4-13.9 MB, bbox tables 0.16-0.40 MB, table indices 83-215 KB)

MAP_FILE_KINDS: tuple[str, ...] = (
    "vector_map",
    "bbox_table",
    "table_index",
    "driveable_area",
    "city_se2",
    "ground_height",
)

__all__ = [
    "CITY_IDS",
    "MAP_FILE_KINDS",
    "TURN_LEFT",
    "TURN_NAMES",
    "TURN_NONE",
    "TURN_RIGHT",
    "CityMap",
    "HDMap",
    "bbox_table_filename",
    "city_prefix",
    "city_se2_filename",
    "city_summary",
    "driveable_area_filename",
    "format_summary",
    "ground_height_filename",
    "load_city",
    "map_filenames",
    "table_index_filename",
    "vector_map_filename",
]


# ---- file names --------------------------------------------------------------------------------


def city_prefix(city: str) -> str:
    """``"PIT"`` -> ``"PIT_10314"``; an unknown city is a user error."""
    if city not in CITY_IDS:
        raise AdmbenchError(f"unknown city {city!r} (Argoverse 1 cities: {', '.join(CITY_IDS)})")
    return f"{city}_{CITY_IDS[city]}"


def vector_map_filename(city: str) -> str:
    return f"pruned_argoverse_{city_prefix(city)}_vector_map.xml"


def bbox_table_filename(city: str) -> str:
    return f"{city_prefix(city)}_halluc_bbox_table.npy"


def table_index_filename(city: str) -> str:
    return f"{city_prefix(city)}_tableidx_to_laneid_map.json"


def driveable_area_filename(city: str) -> str:
    return f"{city_prefix(city)}_driveable_area_mat_2019_05_28.npy"


def city_se2_filename(city: str) -> str:
    return f"{city_prefix(city)}_npyimage_to_city_se2_2019_05_28.npy"


def ground_height_filename(city: str) -> str:
    return f"{city_prefix(city)}_ground_height_mat_2019_05_28.npy"


def map_filenames(city: str) -> dict[str, str]:
    """The six file names of one city, keyed by :data:`MAP_FILE_KINDS`."""
    return {
        "vector_map": vector_map_filename(city),
        "bbox_table": bbox_table_filename(city),
        "table_index": table_index_filename(city),
        "driveable_area": driveable_area_filename(city),
        "city_se2": city_se2_filename(city),
        "ground_height": ground_height_filename(city),
    }


# ---- one city ------------------------------------------------------------------------------------


def _csr_take(ptr: np.ndarray, values: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reorder a CSR (ptr, values) so that new row i is old row rows[i]."""
    lens = ptr[rows + 1] - ptr[rows]
    new_ptr = np.zeros(len(rows) + 1, dtype=np.int64)
    np.cumsum(lens, out=new_ptr[1:])
    idx = np.arange(new_ptr[-1], dtype=np.int64) - np.repeat(new_ptr[:-1], lens) + np.repeat(ptr[rows], lens)
    return new_ptr, values[idx]


class CityMap:
    """One city's lanes (in bbox-table order), lane box index and drivable-area raster.

    Array attributes (L lanes, P centerline points):

    - ``lane_ids`` int64 [L]; ``bboxes`` float64 [L, 4] ``[xmin, ymin, xmax, ymax]``
    - ``centerline_ptr`` int64 [L+1], ``centerline_points`` float64 [P, 2]: lane i's centerline is
      ``centerline_points[centerline_ptr[i]:centerline_ptr[i+1]]`` (x, y; file order)
    - ``turn_directions`` int8 [L] (0 NONE, 1 LEFT, 2 RIGHT), ``is_intersections`` bool [L],
      ``traffic_controls`` bool [L]
    - ``predecessor_ptr``/``predecessor_ids``, ``successor_ptr``/``successor_ids``: CSR of lane ids
      (file order; may name lanes absent from the map, as the official maps can)
    - ``l_neighbors``, ``r_neighbors`` int64 [L]: lane ids, -1 = None
    - ``drivable_area`` uint8 [H, W] (``[row, col]``), ``city_to_image`` float64 [3, 3]
    """

    def __init__(self, name: str, lanes: XmlLanes, table_rows: np.ndarray, bboxes: np.ndarray,
                 drivable_area: np.ndarray, city_to_image: np.ndarray,
                 cell_size: float = DEFAULT_CELL_SIZE) -> None:
        """Build from the parsed XML and the table order: ``table_rows[i]`` = XML way index of row i."""
        self.name = name
        self.city_id = CITY_IDS[name]
        rows = np.asarray(table_rows, dtype=np.int64)
        self.lane_ids = lanes.lane_ids[rows]
        self.bboxes = np.ascontiguousarray(bboxes, dtype=np.float64)
        self.centerline_ptr, self.centerline_points = _csr_take(lanes.centerline_ptr, lanes.centerline_points, rows)
        self.turn_directions = lanes.turn_directions[rows]
        self.is_intersections = lanes.is_intersections[rows]
        self.traffic_controls = lanes.traffic_controls[rows]
        self.l_neighbors = lanes.l_neighbors[rows]
        self.r_neighbors = lanes.r_neighbors[rows]
        self.predecessor_ptr, self.predecessor_ids = _csr_take(lanes.predecessor_ptr, lanes.predecessor_ids, rows)
        self.successor_ptr, self.successor_ids = _csr_take(lanes.successor_ptr, lanes.successor_ids, rows)
        self.num_nodes = lanes.num_nodes
        self.drivable_area = drivable_area
        self.city_to_image = np.asarray(city_to_image, dtype=np.float64)
        self._sorted_ids = np.argsort(self.lane_ids, kind="stable")
        self.index = LaneBoxIndex(self.bboxes, cell_size)

    # ---- lanes ----------------------------------------------------------------------------------

    @property
    def num_lanes(self) -> int:
        return len(self.lane_ids)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of all centerline points."""
        lo, hi = self.centerline_points.min(axis=0), self.centerline_points.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def row_of(self, lane_ids: np.ndarray | list[int] | int, *, strict: bool = True) -> np.ndarray:
        """Table rows of lane ids (vectorised). Unknown ids raise KeyError, or give -1 if not strict."""
        return rows_of_ids(self.lane_ids, self._sorted_ids, lane_ids, strict=strict, where=f"the {self.name} map")

    def centerline(self, row: int) -> np.ndarray:
        """float64 [n, 2] centerline of table row ``row`` (a view)."""
        return self.centerline_points[self.centerline_ptr[row]:self.centerline_ptr[row + 1]]

    def predecessors(self, row: int) -> np.ndarray:
        return self.predecessor_ids[self.predecessor_ptr[row]:self.predecessor_ptr[row + 1]]

    def successors(self, row: int) -> np.ndarray:
        return self.successor_ids[self.successor_ptr[row]:self.successor_ptr[row + 1]]

    # ---- lane box query ---------------------------------------------------------------------------

    def lane_rows_in_boxes(self, xy: np.ndarray, radius: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All (query_index, lane_row) pairs for which the official box query of point ``xy[q]``
        with ``query_search_range_manhattan=radius`` returns that lane; int64 [M] each, sorted by
        query then row. ``radius`` is a scalar, one per query, or one per query and axis [Q, 2];
        coordinates are taken as float64."""
        return self.index.query(np.asarray(xy, dtype=np.float64).reshape(-1, 2), radius)

    def lane_ids_in_xy_bbox(self, x: float, y: float, radius: float = 5.0) -> np.ndarray:
        """Exactly ``ArgoverseMap.get_lane_ids_in_xy_bbox(x, y, city, radius)`` as int64, table order."""
        _, rows = self.index.query(np.array([[x, y]], dtype=np.float64), radius)
        return self.lane_ids[rows]

    # ---- drivable area ------------------------------------------------------------------------------

    def on_drivable_area(self, xy: np.ndarray) -> np.ndarray:
        """``get_raster_layer_points_boolean(xy, city, "driveable_area")``: bool of shape xy[..., 0].

        As officially: round x, y (half to even) to int64, apply the 3x3 transform city -> image in
        float64, truncate to int64, pixel ``[row = y_img, col = x_img]`` counts when
        ``0 < row < H`` and ``0 < col < W`` (index 0 is *out*, as in the official code) and its
        value is 1. Non-finite or absurdly large coordinates are off the area (officially the int
        cast is undefined there).
        """
        pts = np.asarray(xy)
        lead = pts.shape[:-1]
        pts = pts.reshape(-1, pts.shape[-1])[:, :2].astype(np.float64, copy=False)
        ok = np.all(np.isfinite(pts) & (np.abs(pts) < 2.0**52), axis=1)
        city = np.round(np.where(ok[:, None], pts, 0.0)).astype(np.int64)
        transform = np.eye(3)
        transform[:2, :2] = self.city_to_image[:2, :2]
        transform[:2, 2] = self.city_to_image[:2, 2]
        img_f = np.hstack([city, np.ones((len(city), 1))]).dot(transform.T)[:, :2]
        ok &= np.all(np.isfinite(img_f) & (np.abs(img_f) < 2.0**62), axis=1)
        img = np.where(ok[:, None], img_f, 0.0).astype(np.int64)
        h, w = self.drivable_area.shape
        col, row = img[:, 0], img[:, 1]
        ok &= (row > 0) & (row < h) & (col > 0) & (col < w)
        out = np.zeros(len(img), dtype=bool)
        out[ok] = self.drivable_area[row[ok], col[ok]] == 1
        return out.reshape(lead)


# ---- loading -------------------------------------------------------------------------------------


def load_city(root: str | Path, city: str, *, cell_size: float = DEFAULT_CELL_SIZE) -> CityMap:
    """Read and cross-check the six files of ``city`` under ``root``."""
    root = Path(root)
    paths = {k: root / n for k, n in map_filenames(city).items()}
    for kind in MAP_FILE_KINDS:
        if not paths[kind].is_file():
            raise AdmbenchError(f"map file not found (city {city})", paths[kind])

    lanes = read_vector_map(paths["vector_map"])

    p = paths["bbox_table"]
    bboxes = load_npy(p)
    if bboxes.ndim != 2 or bboxes.shape[1] != 4 or bboxes.dtype.kind not in "fiu":
        raise AdmbenchError(f"expected a numeric (L, 4) array, got {bboxes.dtype} {bboxes.shape}", p)
    bboxes = bboxes.astype(np.float64)
    if not np.isfinite(bboxes).all():
        raise AdmbenchError(f"row {int(np.flatnonzero(~np.isfinite(bboxes).all(1))[0])} is not finite", p)
    absurd = (np.abs(bboxes) > MAX_CITY_COORD).any(axis=1)
    if absurd.any():
        raise AdmbenchError(f"row {int(np.flatnonzero(absurd)[0])} lies outside the city frame "
                            f"(|x|, |y| <= {MAX_CITY_COORD:.0f} m)", p)
    inverted = (bboxes[:, 0] > bboxes[:, 2]) | (bboxes[:, 1] > bboxes[:, 3])
    if inverted.any():
        raise AdmbenchError(f"row {int(np.flatnonzero(inverted)[0])} has min > max", p)
    if len(bboxes) != len(lanes.lane_ids):
        raise AdmbenchError(f"has {len(bboxes)} rows but {paths['vector_map'].name} has "
                            f"{len(lanes.lane_ids)} lanes", p)

    p = paths["table_index"]
    table_ids = read_table_index(p, len(bboxes))
    order = np.argsort(lanes.lane_ids)
    srt = lanes.lane_ids[order]
    pos = np.minimum(np.searchsorted(srt, table_ids), len(srt) - 1)
    missing = srt[pos] != table_ids
    if missing.any():
        i = int(np.flatnonzero(missing)[0])
        raise AdmbenchError(f"row {i}: lane id {table_ids[i]} is not in {paths['vector_map'].name}", p)
    if len(np.unique(table_ids)) != len(table_ids):
        u, c = np.unique(table_ids, return_counts=True)
        raise AdmbenchError(f"lane id {u[c > 1][0]} has more than one row", p)
    table_rows = order[pos]

    p = paths["driveable_area"]
    da = load_npy(p)
    if da.ndim != 2 or da.dtype != np.uint8 or min(da.shape) == 0:
        raise AdmbenchError(f"expected a non-empty 2-D uint8 raster, got {da.dtype} {da.shape}", p)

    p = paths["city_se2"]
    se2 = load_npy(p)
    if se2.shape != (3, 3) or se2.dtype.kind not in "fiu" or not np.isfinite(se2).all():
        raise AdmbenchError(f"expected a finite 3x3 matrix, got {se2.dtype} {se2.shape}", p)

    p = paths["ground_height"]
    gh_shape, gh_dtype = npy_header(p)
    if gh_shape != da.shape or gh_dtype.kind not in "fiub":
        raise AdmbenchError(f"expected a numeric raster of the drivable-area shape {da.shape}, "
                            f"got {gh_dtype} {gh_shape}", p)

    return CityMap(city, lanes, table_rows, bboxes, da, se2, cell_size)


class HDMap:
    """A map directory; cities load on first ``hdmap[city]`` and are then kept.

    Pickling keeps only the directory, so worker processes receive it cheaply and load what they use
    (or :meth:`install` the cities their parent loaded).
    """

    def __init__(self, root: str | Path, *, cell_size: float = DEFAULT_CELL_SIZE) -> None:
        self.root = Path(root)
        self.cell_size = cell_size
        self._cities: dict[str, CityMap] = {}
        if not self.root.is_dir():
            raise AdmbenchError("map directory not found", self.root)

    def available_cities(self) -> list[str]:
        """Cities whose six files are all present (not yet validated)."""
        return [c for c in CITY_IDS if not self.missing_files(c)]

    def present_cities(self) -> list[str]:
        """Cities with at least one of their six files here (complete or not)."""
        return [c for c in CITY_IDS if len(self.missing_files(c)) < len(MAP_FILE_KINDS)]

    def missing_files(self, city: str) -> list[str]:
        """The names of ``city``'s map files that are not here."""
        return [n for n in map_filenames(city).values() if not (self.root / n).is_file()]

    def require_complete(self, cities: list[str]) -> None:
        """Refuse (naming the first missing file) unless each city has all six files: a folder
        that lost one file is a broken map, not a folder holding the other city only."""
        for c in cities:
            missing = self.missing_files(c)
            if missing:
                more = f" (and {len(missing) - 1} more of its six files)" if len(missing) > 1 else ""
                raise AdmbenchError(f"map file not found (city {c}){more}", self.root / missing[0])

    def city(self, name: str) -> CityMap:
        cm = self._cities.get(name)
        if cm is None:
            cm = self._cities[name] = load_city(self.root, name, cell_size=self.cell_size)
        return cm

    __getitem__ = city

    def load_all(self) -> dict[str, CityMap]:
        """Load every available city now; the loaded cities by name (for :meth:`install`)."""
        return {c: self.city(c) for c in self.available_cities()}

    def install(self, cities: dict[str, CityMap]) -> None:
        """Take cities another process loaded from this same directory (a converter worker gets
        them from its parent instead of parsing the files again)."""
        self._cities.update(cities)

    def __getstate__(self) -> dict:
        return {"root": self.root, "cell_size": self.cell_size}

    def __setstate__(self, state: dict) -> None:
        self.root = state["root"]
        self.cell_size = state["cell_size"]
        self._cities = {}

    def __repr__(self) -> str:
        return f"HDMap({str(self.root)!r}, loaded={sorted(self._cities)})"


# ---- summary (admbench maps info) ----------------------------------------------------------------


def city_summary(cm: CityMap) -> dict:
    """Counts of every lane attribute, as in the data pack's README table."""
    def has(ptr: np.ndarray) -> int:
        return int((np.diff(ptr) > 0).sum())

    return {
        "city": cm.name,
        "city_id": cm.city_id,
        "lanes": cm.num_lanes,
        "nodes": cm.num_nodes,
        "centerline_points": len(cm.centerline_points),
        "extent": list(cm.extent),
        "turn_left": int((cm.turn_directions == TURN_LEFT).sum()),
        "turn_right": int((cm.turn_directions == TURN_RIGHT).sum()),
        "turn_none": int((cm.turn_directions == TURN_NONE).sum()),
        "intersections": int(cm.is_intersections.sum()),
        "traffic_control": int(cm.traffic_controls.sum()),
        "with_successor": has(cm.successor_ptr),
        "with_predecessor": has(cm.predecessor_ptr),
        "successor_links": len(cm.successor_ids),
        "predecessor_links": len(cm.predecessor_ids),
        "with_left_neighbor": int((cm.l_neighbors >= 0).sum()),
        "with_right_neighbor": int((cm.r_neighbors >= 0).sum()),
        "raster_shape": list(cm.drivable_area.shape),
        "drivable_pixels": int(np.count_nonzero(cm.drivable_area == 1)),
    }


def format_summary(summary: dict) -> str:
    """Human-readable lines for one :func:`city_summary`."""
    s = summary
    x0, y0, x1, y1 = s["extent"]
    lines = [
        f"{s['city']} ({s['city_id']}): {s['lanes']:,} lanes, {s['nodes']:,} nodes, "
        f"{s['centerline_points']:,} centerline points",
        f"  extent            x {x0:.1f} .. {x1:.1f}, y {y0:.1f} .. {y1:.1f} ({x1 - x0:.0f} x {y1 - y0:.0f} m)",
        f"  turn direction    LEFT {s['turn_left']:,}  RIGHT {s['turn_right']:,}  NONE {s['turn_none']:,}",
        f"  is_intersection   {s['intersections']:,}",
        f"  traffic control   {s['traffic_control']:,}",
        f"  with successor    {s['with_successor']:,} ({s['successor_links']:,} links)",
        f"  with predecessor  {s['with_predecessor']:,} ({s['predecessor_links']:,} links)",
        f"  left neighbour    {s['with_left_neighbor']:,}",
        f"  right neighbour   {s['with_right_neighbor']:,}",
        f"  drivable area     {s['drivable_pixels']:,} px of {s['raster_shape'][0]} x {s['raster_shape'][1]}",
    ]
    return "\n".join(lines)
