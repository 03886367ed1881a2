"""Write a :class:`RoadNetwork` as the six official Argoverse 1 map files of its city.

The formats follow ../shared/reference/argoverse1.md section 2 and the test pack's README byte for
byte where they say anything: XML nodes before ways, node ids from 0 in order of first use and
shared where two lanes have a bit-identical point, tags with ``k`` before ``v``, ``True``/``False``
and ``None``/int strings, predecessor / successor tags after the ``nd`` refs; a float64 (L, 4)
bbox table of the centerline ± 1.9 m; ``{"row": lane_id}`` json; a uint8 drivable-area raster at
1 m/px indexed [row = y, col = x] with the 3x3 city -> image translation that makes every index
positive; and a zero ground-height raster on the same grid (uint8, as the test pack stores it).
"""

from __future__ import annotations

import io
import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from admbench.core.atomic import write_bytes_atomic
from admbench.datasets.synth.network import RoadNetwork, build_network
from admbench.maps.hdmap import map_filenames

_TURN_NAMES = ("NONE", "LEFT", "RIGHT")
HALLUC_HALF_WIDTH = 1.9  # m: half of the 3.8 m lane polygon
RASTER_MARGIN = 100  # m of raster around the centerline bounds
DRIVABLE_RADIUS = 2.5  # m: a pixel is drivable within this distance of a centerline



def map_file_names(city: str) -> dict[str, str]:
    """The six official file names of one city, keyed by the map reader's file kinds."""
    return map_filenames(city)


def vector_map_xml(net: RoadNetwork) -> str:
    """The XML text: all nodes (ids by first use, shared joints) and then one way per lane."""
    node_of: dict[tuple[float, float], int] = {}
    node_lines: list[str] = []
    refs: list[list[int]] = []
    for pts in net.centerlines.tolist():
        lane_refs = []
        for x, y in pts:
            key = (x, y)
            nid = node_of.get(key)
            if nid is None:
                nid = node_of[key] = len(node_lines)
                node_lines.append(f'<node id="{nid}" x="{x!r}" y="{y!r}" />')
            lane_refs.append(nid)
        refs.append(lane_refs)
    ids = net.lane_ids.tolist()
    way_lines: list[str] = []
    for i, lane_id in enumerate(ids):
        ln, rn = int(net.l_neighbor[i]), int(net.r_neighbor[i])
        way_lines.append(f'<way lane_id="{lane_id}">')
        way_lines.append(f'<tag k="has_traffic_control" v="{bool(net.traffic_control[i])}" />')
        way_lines.append(f'<tag k="turn_direction" v="{_TURN_NAMES[int(net.turn[i])]}" />')
        way_lines.append(f'<tag k="is_intersection" v="{bool(net.is_intersection[i])}" />')
        way_lines.append(f'<tag k="l_neighbor_id" v="{ids[ln] if ln >= 0 else None}" />')
        way_lines.append(f'<tag k="r_neighbor_id" v="{ids[rn] if rn >= 0 else None}" />')
        way_lines.extend(f'<nd ref="{r}" />' for r in refs[i])
        way_lines.extend(f'<tag k="predecessor" v="{ids[p]}" />' for p in net.predecessors[i])
        way_lines.extend(f'<tag k="successor" v="{ids[s]}" />' for s in net.successors[i])
        way_lines.append("</way>")
    return "\n".join(["<ArgoverseVectorMap>", *node_lines, *way_lines, "</ArgoverseVectorMap>"]) + "\n"


def bbox_table(net: RoadNetwork) -> np.ndarray:
    """float64 (L, 4) [xmin, ymin, xmax, ymax] of each centerline ± 1.9 m, rows in XML order."""
    lo = net.centerlines.min(axis=1) - HALLUC_HALF_WIDTH
    hi = net.centerlines.max(axis=1) + HALLUC_HALF_WIDTH
    return np.concatenate([lo, hi], axis=1).astype(np.float64)


def raster_transform(net: RoadNetwork) -> tuple[np.ndarray, tuple[int, int]]:
    """The 3x3 city -> image SE(2) (a pure translation) and the raster shape (rows, cols)."""
    pts = net.centerlines.reshape(-1, 2)
    lo = np.floor(pts.min(axis=0)).astype(int) - RASTER_MARGIN
    hi = np.ceil(pts.max(axis=0)).astype(int) + RASTER_MARGIN
    se2 = np.array([[1.0, 0.0, -float(lo[0])], [0.0, 1.0, -float(lo[1])], [0.0, 0.0, 1.0]])
    return se2, (int(hi[1] - lo[1] + 1), int(hi[0] - lo[0] + 1))


def drivable_raster(net: RoadNetwork, se2: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """uint8 0/1: pixels within 2.5 m of a centerline, plus the junction discs (no holes inside)."""
    seg0 = net.centerlines[:, :-1].reshape(-1, 2)
    seg1 = net.centerlines[:, 1:].reshape(-1, 2)
    n_sub = np.maximum(np.ceil(np.linalg.norm(seg1 - seg0, axis=1) / 0.5).astype(int), 1)
    rep = np.repeat(np.arange(len(seg0)), n_sub)
    frac = (np.arange(n_sub.sum()) - np.repeat(np.cumsum(n_sub) - n_sub, n_sub)) / np.repeat(n_sub, n_sub)
    dense = seg0[rep] + (seg1[rep] - seg0[rep]) * frac[:, None]
    dense = np.concatenate([dense, net.centerlines[:, -1]])
    tx, ty = int(se2[0, 2]), int(se2[1, 2])
    raster = np.zeros(shape, dtype=np.uint8)
    r = int(np.ceil(DRIVABLE_RADIUS)) + 1
    offs = np.stack(np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1)), axis=-1).reshape(-1, 2)
    base = np.round(dense).astype(np.int64)
    for dx, dy in offs:  # (2r+1)^2 vectorised passes
        cx, cy = base[:, 0] + dx, base[:, 1] + dy
        ok = np.hypot(cx - dense[:, 0], cy - dense[:, 1]) <= DRIVABLE_RADIUS
        raster[cy[ok] + ty, cx[ok] + tx] = 1
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    for (jx, jy), rad in zip(net.junction_centres, net.junction_radii):
        r0, r1 = int(jy) + ty - int(rad) - 2, int(jy) + ty + int(rad) + 3
        c0, c1 = int(jx) + tx - int(rad) - 2, int(jx) + tx + int(rad) + 3
        disc = np.hypot(xx[r0:r1, c0:c1] - tx - jx, yy[r0:r1, c0:c1] - ty - jy) <= rad
        raster[r0:r1, c0:c1] |= disc.astype(np.uint8)
    return raster


def _npy_bytes(array: np.ndarray) -> bytes:
    sink = io.BytesIO()
    np.save(sink, array, allow_pickle=False)
    return sink.getvalue()


def network_map_bytes(net: RoadNetwork) -> dict[str, bytes]:
    """The six files of ``net``'s city as bytes, keyed by file name."""
    names = map_file_names(net.city)
    se2, shape = raster_transform(net)
    table = json.dumps({str(i): int(v) for i, v in enumerate(net.lane_ids.tolist())})
    return {
        names["vector_map"]: vector_map_xml(net).encode("ascii"),
        names["bbox_table"]: _npy_bytes(bbox_table(net)),
        names["table_index"]: table.encode("ascii"),
        names["driveable_area"]: _npy_bytes(drivable_raster(net, se2, shape)),
        names["city_se2"]: _npy_bytes(se2),
        names["ground_height"]: _npy_bytes(np.zeros(shape, dtype=np.uint8)),
    }


@lru_cache(maxsize=4)
def map_file_bytes(city: str) -> dict[str, bytes]:
    """The six files of the synthetic ``city`` as bytes (built once per process)."""
    return network_map_bytes(build_network(city))


def write_map_files(city: str | RoadNetwork, map_dir: Path) -> list[Path]:
    """Write the six files of a synthetic city (a name, or a network) into ``map_dir``.

    Each file goes to a temporary name first and is renamed when complete.
    """
    map_dir = Path(map_dir)
    map_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(city, RoadNetwork):
        payload = map_file_bytes(city.city) if city is build_network(city.city) else network_map_bytes(city)
    else:
        payload = map_file_bytes(city)
    paths = []
    for name, data in payload.items():
        paths.append(write_bytes_atomic(map_dir / name, data))
    return paths
