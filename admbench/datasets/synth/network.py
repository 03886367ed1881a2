"""The synthetic road graph: a jittered, partly curved street grid with multi-lane two-way roads
and intersections whose connector lanes carry turn directions.

Why a grid: it is the smallest layout that gives every lane a successor (no dead ends, so actors
never run off the map), signalised 3- and 4-way junctions where futures fork, and city blocks of
real size (~100 m). Jitter, curved roads, random lane counts and a few removed blocks keep it from
being a lattice a model could memorise by heading alone.

Lanes are stored exactly as the Argoverse map holds them: segments of 10 waypoints (10-40 m),
right-hand traffic, predecessor / successor links whose joints share a bit-identical point, left /
right neighbours on multi-lane roads (3.5 m apart, matching stations) and connector lanes inside
intersections labelled by the same geometric turn rule the reference pack documents.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

LANE_WIDTH = 3.5  # m between neighbouring lane centerlines
WAYPOINTS = 10  # per lane segment, like the official map
TURN_NONE, TURN_LEFT, TURN_RIGHT = 0, 1, 2


@dataclass(frozen=True)
class CityLayout:
    """The knobs that make one synthetic city differ from the other."""

    name: str  # "PIT" | "MIA"
    city_id: int  # 10314 | 10316
    rows: int
    cols: int
    spacing: tuple[float, float]  # block size along the grid's x, y (m)
    rotation_deg: float
    origin: tuple[float, float]  # city coordinates of grid node (0, 0)
    jitter: float  # node position noise (m)
    curve: float  # max lateral bulge of a road's axis (m)
    lane_probs: tuple[float, ...]  # P(1 lane), P(2 lanes), ... per direction
    removed_edges: float  # share of grid edges dropped (keeping connectivity)
    signal_share: float  # share of 3/4-way junctions with traffic control
    lane_id_base: int
    map_seed: int


LAYOUTS: dict[str, CityLayout] = {
    "PIT": CityLayout("PIT", 10314, 6, 7, (118.0, 96.0), 23.0, (2150.0, 1050.0), 14.0, 22.0,
                      (0.6, 0.4), 0.12, 0.75, 9_600_000, 10314),
    "MIA": CityLayout("MIA", 10316, 8, 5, (92.0, 124.0), -7.0, (420.0, 1520.0), 7.0, 9.0,
                      (0.35, 0.5, 0.15), 0.06, 0.9, 12_800_000, 10316),
}


@dataclass
class RoadNetwork:
    """One city's lanes as arrays (index = row of the bbox table = XML way order)."""

    city: str
    city_id: int
    lane_ids: np.ndarray  # int64 [L]
    centerlines: np.ndarray  # float64 [L, 10, 2]
    turn: np.ndarray  # int8 [L]: 0 NONE, 1 LEFT, 2 RIGHT
    is_intersection: np.ndarray  # bool [L]
    traffic_control: np.ndarray  # bool [L]
    l_neighbor: np.ndarray  # int64 [L], lane index or -1
    r_neighbor: np.ndarray  # int64 [L], lane index or -1
    successors: list[list[int]]  # lane indices, ascending lane id
    predecessors: list[list[int]]
    junction_centres: np.ndarray  # float64 [J, 2]
    junction_radii: np.ndarray  # float64 [J]
    lane_junction: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # int64 [L], -1 on roads

    @property
    def num_lanes(self) -> int:
        return len(self.lane_ids)

    def lengths(self) -> np.ndarray:
        """Centerline length of every lane (m)."""
        return np.linalg.norm(np.diff(self.centerlines, axis=1), axis=2).sum(axis=1)


def _rot(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _wrap(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def turn_label(points: np.ndarray) -> int:
    """The reference pack's rule: accumulated heading change D over 30 deg with mean radius <= 50 m."""
    seg = np.diff(points, axis=0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    d = float(np.sum(_wrap(np.diff(heading))))
    length = float(np.linalg.norm(seg, axis=1).sum())
    if abs(d) < np.deg2rad(30) or length / max(abs(d), 1e-9) > 50.0:
        return TURN_NONE
    return TURN_LEFT if d > 0 else TURN_RIGHT


def _connected(n: int, edges: list[tuple[int, int]]) -> bool:
    adj: list[list[int]] = [[] for _ in range(n)]
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    seen, stack = {0}, [0]
    while stack:
        for w in adj[stack.pop()]:
            if w not in seen:
                seen.add(w)
                stack.append(w)
    return len(seen) == n


def _resample(poly: np.ndarray, n: int) -> np.ndarray:
    """n points evenly spaced in arc length along a dense polyline."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, poly[:, 0]), np.interp(t, s, poly[:, 1])], axis=1)


def _bezier(p0: np.ndarray, c0: np.ndarray, c1: np.ndarray, p1: np.ndarray, n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return ((1 - t) ** 3) * p0 + 3 * ((1 - t) ** 2) * t * c0 + 3 * (1 - t) * t * t * c1 + (t**3) * p1


@lru_cache(maxsize=4)
def build_network(city: str) -> RoadNetwork:
    """Build (once per process) the synthetic road network of ``city`` ("PIT" or "MIA")."""
    lay = LAYOUTS[city]
    rng = np.random.default_rng(lay.map_seed)
    rot = _rot(lay.rotation_deg)
    # --- junction graph -------------------------------------------------------------------
    gi, gj = np.meshgrid(np.arange(lay.cols), np.arange(lay.rows), indexing="xy")
    grid = np.stack([gi.ravel() * lay.spacing[0], gj.ravel() * lay.spacing[1]], axis=1)
    grid = grid + rng.uniform(-lay.jitter, lay.jitter, grid.shape)
    nodes = grid @ rot.T + np.asarray(lay.origin)
    n_nodes = len(nodes)
    edges = [(r * lay.cols + c, r * lay.cols + c + 1) for r in range(lay.rows) for c in range(lay.cols - 1)]
    edges += [(r * lay.cols + c, (r + 1) * lay.cols + c) for r in range(lay.rows - 1) for c in range(lay.cols)]
    order = rng.permutation(len(edges))
    target_removed = int(round(lay.removed_edges * len(edges)))
    removed: set[int] = set()
    for e in order:
        if len(removed) >= target_removed:
            break
        trial = [edges[k] for k in range(len(edges)) if k not in removed and k != e]
        deg = np.bincount(np.asarray(trial).ravel(), minlength=n_nodes)
        if deg.min() >= 2 and _connected(n_nodes, trial):
            removed.add(int(e))
    edges = [edges[k] for k in range(len(edges)) if k not in removed]
    n_lanes_edge = [int(rng.choice(len(lay.lane_probs), p=np.asarray(lay.lane_probs))) + 1 for _ in edges]
    bulge = [float(rng.uniform(-lay.curve, lay.curve)) if rng.random() < 0.5 else 0.0 for _ in edges]
    max_lanes = np.ones(n_nodes, dtype=int)
    for (a, b), k in zip(edges, n_lanes_edge):
        max_lanes[a] = max(max_lanes[a], k)
        max_lanes[b] = max(max_lanes[b], k)
    radius = 5.5 + LANE_WIDTH * max_lanes
    degree = np.bincount(np.asarray(edges).ravel(), minlength=n_nodes)
    signalised = (degree >= 3) & (rng.random(n_nodes) < lay.signal_share)

    centerlines: list[np.ndarray] = []
    l_nb: list[int] = []
    r_nb: list[int] = []
    lane_junction: list[int] = []
    succ: dict[int, set[int]] = {}

    def new_lane(points: np.ndarray, junction: int = -1) -> int:
        centerlines.append(points)
        l_nb.append(-1)
        r_nb.append(-1)
        lane_junction.append(junction)
        return len(centerlines) - 1

    # --- road lanes ---------------------------------------------------------------------------
    # directed road (u, v) -> (lanes [k][segment] = lane index, end heading at v, start heading at u)
    roads: dict[tuple[int, int], tuple[list[list[int]], float, float]] = {}
    for (a, b), k_lanes, amp in zip(edges, n_lanes_edge, bulge):
        pa, pb = nodes[a], nodes[b]
        chord = pb - pa
        normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
        ctrl = (pa + pb) / 2 + normal * amp
        dense = _bezier(pa, (pa + 2 * ctrl) / 3, (pb + 2 * ctrl) / 3, pb, 600)
        keep = (np.linalg.norm(dense - pa, axis=1) >= radius[a]) & (np.linalg.norm(dense - pb, axis=1) >= radius[b])
        idx = np.flatnonzero(keep)
        dense = dense[idx[0] : idx[-1] + 1]
        length = float(np.linalg.norm(np.diff(dense, axis=0), axis=1).sum())
        n_seg = max(1, int(round(length / 26.0)))
        axis = _resample(dense, n_seg * (WAYPOINTS - 1) + 1)
        tangent = np.gradient(axis, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        right = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
        for u, v, sign in ((a, b, 1.0), (b, a, -1.0)):
            lanes: list[list[int]] = []
            for k in range(k_lanes):
                pts = axis + sign * right * (LANE_WIDTH * (k + 0.5))
                if sign < 0:
                    pts = pts[::-1].copy()
                segs = []
                for j in range(n_seg):
                    seg_pts = pts[j * (WAYPOINTS - 1) : (j + 1) * (WAYPOINTS - 1) + 1].copy()
                    if segs:  # the joint is the previous segment's last point, bit for bit
                        seg_pts[0] = centerlines[segs[-1]][-1]
                    segs.append(new_lane(seg_pts))
                for s0, s1 in zip(segs[:-1], segs[1:]):
                    succ.setdefault(s0, set()).add(s1)
                lanes.append(segs)
            for k in range(k_lanes):  # k = 0 is the innermost (leftmost) lane
                for j, lane in enumerate(lanes[k]):
                    if k > 0:
                        l_nb[lane] = lanes[k - 1][j]
                    if k + 1 < k_lanes:
                        r_nb[lane] = lanes[k + 1][j]
            first, last = centerlines[lanes[0][0]], centerlines[lanes[0][-1]]
            h_end = float(np.arctan2(*(last[-1] - last[-2])[::-1]))
            h_start = float(np.arctan2(*(first[1] - first[0])[::-1]))
            roads[(u, v)] = (lanes, h_end, h_start)

    # --- intersections: connector lanes from every incoming lane to its allowed exits -----------
    for v in range(n_nodes):
        incoming = [(u, w) for (u, w) in roads if w == v]
        outgoing = [(w, x) for (w, x) in roads if w == v]
        for road_in in incoming:
            lanes_in, h_in, _ = roads[road_in]
            exits = [r for r in outgoing if r[1] != road_in[0]]
            n = len(lanes_in)
            kinds = {}
            for road_out in exits:
                delta = float(_wrap(roads[road_out][2] - h_in))
                kinds[road_out] = "S" if len(exits) == 1 or abs(delta) < np.deg2rad(40) else ("L" if delta > 0 else "R")
            fallback = next((r for r in exits if kinds[r] == "S"), None) or next(r for r in exits if kinds[r] == "L")
            for road_out in exits:
                lanes_out = roads[road_out][0]
                m = len(lanes_out)
                if kinds[road_out] == "S":  # every in lane and every out lane takes part
                    pairs = {(k, min(k, m - 1)) for k in range(n)} | {(min(j, n - 1), j) for j in range(m)}
                elif kinds[road_out] == "L":
                    pairs = {(0, 0)}
                else:
                    pairs = {(n - 1, m - 1)}
                if road_out == fallback and kinds[road_out] != "S":  # T-junction stem: middle lanes turn left
                    pairs |= {(k, min(k, m - 1)) for k in range(n - 1)}
                for k_in, k_out in sorted(pairs):
                    src = lanes_in[k_in][-1]
                    dst = lanes_out[k_out][0]
                    p0, p1 = centerlines[src][-1], centerlines[dst][0]
                    d_in = p0 - centerlines[src][-2]
                    d_out = centerlines[dst][1] - p1
                    d_in /= np.linalg.norm(d_in)
                    d_out /= np.linalg.norm(d_out)
                    lam = 0.42 * float(np.linalg.norm(p1 - p0))
                    pts = _bezier(p0, p0 + d_in * lam, p1 - d_out * lam, p1, 80)
                    pts = _resample(pts, WAYPOINTS)
                    pts[0], pts[-1] = p0, p1  # shared joints, bit for bit
                    con = new_lane(pts, junction=v)
                    succ.setdefault(src, set()).add(con)
                    succ.setdefault(con, set()).add(dst)

    n_lanes = len(centerlines)
    cl = np.stack(centerlines)
    lj = np.asarray(lane_junction, dtype=np.int64)
    turn = np.array([turn_label(p) for p in cl], dtype=np.int8)
    in_junction = lj >= 0
    is_inter = (in_junction & (degree[np.maximum(lj, 0)] >= 3)) | (turn != TURN_NONE)
    control = in_junction & signalised[np.maximum(lj, 0)]
    # lane ids: increasing in XML order with small gaps, like the official (non-contiguous) ids
    gaps = rng.integers(1, 4, n_lanes)
    lane_ids = lay.lane_id_base + np.cumsum(gaps).astype(np.int64)
    successors = [sorted(succ.get(i, ())) for i in range(n_lanes)]
    predecessors: list[list[int]] = [[] for _ in range(n_lanes)]
    for i, ss in enumerate(successors):
        for s in ss:
            predecessors[s].append(i)
    predecessors = [sorted(p) for p in predecessors]
    return RoadNetwork(
        city=lay.name,
        city_id=lay.city_id,
        lane_ids=lane_ids,
        centerlines=cl,
        turn=turn,
        is_intersection=is_inter,
        traffic_control=control,
        l_neighbor=np.asarray(l_nb, dtype=np.int64),
        r_neighbor=np.asarray(r_nb, dtype=np.int64),
        successors=successors,
        predecessors=predecessors,
        junction_centres=nodes,
        junction_radii=radius.astype(np.float64),
        lane_junction=lj,
    )
