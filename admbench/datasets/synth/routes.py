"""The synthetic city's routes: random walks through the lane graph resampled every :data:`DS` metres,
with a curvature speed limit, so that an actor of a scene is a (route, arc length) pair.

Many routes share a lane and then part at a junction, which makes the future of an actor approaching
a fork multimodal. Argoverse 2's longer scenes take longer routes (:data:`AV2_ROUTES`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from admbench.datasets.synth.network import RoadNetwork, build_network

ROUTE_LEN = 320.0  # m of each route
DS = 0.5  # m between route samples
V_MAX = 19.5  # m/s (below the 20 m/s bound with room for tracking noise)
A_LAT = 2.5  # m/s^2 lateral acceleration allowed in curves
A_LONG = 2.5  # m/s^2 braking allowed into a curve
NUM_ROUTES = 1400
MAX_STOPS = 12
CELL = 40.0  # m, spatial index cell
# route_library(route_len, fork margins before/after, candidate margins before/after) for AV2's
# 11 s scenes: the AV1 values scaled by the longer history (4.9 s) and future (6 s)
AV2_ROUTES = {"route_len": 560.0, "fork_before": 150.0, "fork_after": 170.0, "cand_before": 110.0,
              "cand_after": 130.0}


@dataclass
class RouteLibrary:
    """Routes of one city, resampled every DS metres, with their junction entries."""

    net: RoadNetwork
    xy: np.ndarray  # float64 [R, P, 2]
    lane: np.ndarray  # int32 [R, P]: lane index under each sample
    vlim: np.ndarray  # float64 [R, P]: curvature speed limit
    stops: np.ndarray  # float64 [R, MAX_STOPS]: arc of each junction entry, +inf padded
    is_fork: np.ndarray  # bool [R, MAX_STOPS]: the lane before it has >= 2 successors
    fork_route: np.ndarray  # int64 [F]: (route, arc) pairs usable as an AGENT's fork
    fork_arc: np.ndarray  # float64 [F]
    cand_route: np.ndarray  # int64 [C]: candidate actor places sorted by cell
    cand_arc: np.ndarray  # float64 [C]
    cell_start: np.ndarray  # int64 [nx*ny + 1] CSR offsets into cand_*
    grid_origin: np.ndarray  # float64 [2]
    grid_shape: tuple[int, int]  # (nx, ny)
    flat_xy: np.ndarray = field(init=False)  # xy as [R * P, 2], contiguous for np.take
    flat_vlim: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.flat_xy = np.ascontiguousarray(self.xy).reshape(-1, 2)
        self.flat_vlim = np.ascontiguousarray(self.vlim).ravel()

    def position(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """City xy [..., 2] at arc ``s`` (clamped to the route) of ``route`` (broadcast together).

        Flat 1-D takes: much faster than 2-D fancy indexing into ``xy``.
        """
        p = self.xy.shape[1]
        u = np.clip(s / DS, 0.0, p - 1.000001)
        i0 = u.astype(np.int64)
        f = u - i0
        idx = route * p + i0
        a = np.take(self.flat_xy, idx, axis=0)
        b = np.take(self.flat_xy, idx + 1, axis=0)
        b -= a
        b *= f[..., None]
        b += a
        return b

    def speed_cap(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The curvature speed limit at arc ``s`` of ``route``."""
        p = self.xy.shape[1]
        return np.take(self.flat_vlim, route * p + np.clip((s * (1.0 / DS)).astype(np.int64), 0, p - 1))

    def sample_near(self, rng: np.random.Generator, centre: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, ...]:
        """``k[b]`` random candidate places in the 3x3 cells around ``centre[b]``.

        Returns (scene index, route, arc) arrays of length k.sum(); a scene with no candidate
        around it falls back to uniform candidates over the whole city.
        """
        nx, ny = self.grid_shape
        c = np.floor((centre - self.grid_origin) / CELL).astype(np.int64)
        d = np.array([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
        cx, cy = c[:, None, 0] + d[None, :, 0], c[:, None, 1] + d[None, :, 1]
        inside = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
        cell = np.where(inside, cx * ny + cy, 0)
        counts = np.where(inside, self.cell_start[cell + 1] - self.cell_start[cell], 0)  # [B, 9]
        scene = np.repeat(np.arange(len(k)), k)
        cum = np.cumsum(counts, axis=1)[scene]  # [K, 9]
        total = cum[:, -1]
        pick = np.floor(rng.random(len(scene)) * np.maximum(total, 1)).astype(np.int64)
        which = (pick[:, None] >= cum).sum(axis=1).clip(0, 8)
        before = np.where(which > 0, cum[np.arange(len(scene)), which - 1], 0)
        idx = self.cell_start[cell[scene, which]] + (pick - before)
        empty = total == 0
        idx[empty] = rng.integers(0, len(self.cand_route), int(empty.sum()))
        return scene, self.cand_route[idx], self.cand_arc[idx]


def _smooth_limit(vlim: np.ndarray) -> np.ndarray:
    """Make the speed limit reachable: v^2 may change by at most 2*A_LONG per metre travelled."""
    v2 = vlim**2
    step = 2.0 * A_LONG * DS
    for p in range(v2.shape[1] - 2, -1, -1):  # braking before a curve
        v2[:, p] = np.minimum(v2[:, p], v2[:, p + 1] + step)
    for p in range(1, v2.shape[1]):  # accelerating out of it
        v2[:, p] = np.minimum(v2[:, p], v2[:, p - 1] + step)
    return np.sqrt(v2)


@lru_cache(maxsize=4)
def route_library(city: str, num_routes: int = NUM_ROUTES, seed: int = 0, *, route_len: float = ROUTE_LEN,
                  fork_before: float = 70.0, fork_after: float = 85.0, cand_before: float = 45.0,
                  cand_after: float = 65.0) -> RouteLibrary:
    """Build (once per process) the route library of ``city``; deterministic in ``seed``. Routes are
    ``route_len`` m; forks and candidate places keep the given margins (m) from the route's ends."""
    net = build_network(city)
    rng = np.random.default_rng([seed, net.city_id])
    cl = net.centerlines
    lengths = net.lengths()
    road_lanes = np.flatnonzero(net.lane_junction < 0)
    n_pts = int(round(route_len / DS)) + 1
    xy = np.empty((num_routes, n_pts, 2))
    lane = np.empty((num_routes, n_pts), dtype=np.int32)
    stops = np.full((num_routes, MAX_STOPS), np.inf)
    is_fork = np.zeros((num_routes, MAX_STOPS), dtype=bool)
    # plain Python views of the graph and pre-drawn randomness: the walk below is a scalar loop
    l_nb, r_nb = net.l_neighbor.tolist(), net.r_neighbor.tolist()
    in_junction = (net.lane_junction >= 0).tolist()
    entry = (net.lane_junction >= 0) & net.is_intersection
    entry_l = entry.tolist()
    length_l = lengths.tolist()
    succ = net.successors
    blends: dict[tuple[int, int], tuple[np.ndarray, float]] = {}
    w = np.linspace(0.0, 1.0, cl.shape[1])
    w = (w * w * (3 - 2 * w))[:, None]
    starts = rng.choice(road_lanes, num_routes).tolist()
    draws = rng.random((num_routes, 256, 3)).tolist()
    for r in range(num_routes):
        cur = starts[r]
        pieces, owners, entries = [cl[cur]], [cur], []
        total = length_l[cur]
        u = draws[r]
        step = 0
        while total < route_len + 2 * DS:
            u_change, u_side, u_exit = u[step % 256]
            step += 1
            nb = [n for n in (l_nb[cur], r_nb[cur]) if n >= 0]
            options = succ[cur]
            if not options:  # a dead end (none in these layouts): the route stops, positions clamp
                break
            if nb and not in_junction[cur] and u_change < 0.12:
                # lane change over the next segment: blend station by station into the neighbour's twin
                side = nb[int(u_side * len(nb))]
                if succ[side]:
                    a, b = options[0], succ[side][0]
                    if b in (l_nb[a], r_nb[a]):
                        if (a, b) not in blends:
                            pts = (1 - w) * cl[a] + w * cl[b]
                            blends[(a, b)] = (pts[1:], float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()))
                        pts, blend_len = blends[(a, b)]
                        pieces.append(pts)
                        owners.append(b)
                        total += blend_len
                        cur = b
                        continue
            nxt = options[int(u_exit * len(options))]
            if entry_l[nxt]:
                entries.append((total, len(options) >= 2))
            pieces.append(cl[nxt][1:])
            owners.append(nxt)
            total += length_l[nxt]
            cur = nxt
        sizes = [len(p) for p in pieces]
        poly = np.concatenate(pieces)
        own = np.repeat(np.asarray(owners), sizes)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
        t = np.arange(n_pts) * DS
        xy[r, :, 0] = np.interp(t, arc, poly[:, 0])
        xy[r, :, 1] = np.interp(t, arc, poly[:, 1])
        lane[r] = own[np.clip(np.searchsorted(arc, t, side="right"), 1, len(own) - 1)]
        for j, (s, fork) in enumerate(entries[:MAX_STOPS]):
            stops[r, j], is_fork[r, j] = s, fork
    # curvature speed limit, from heading change over +-2.5 m
    d = np.diff(xy, axis=1)
    heading = np.unwrap(np.arctan2(d[..., 1], d[..., 0]), axis=1)
    heading = np.concatenate([heading, heading[:, -1:]], axis=1)
    k = 5
    pad = np.pad(heading, ((0, 0), (k, k)), mode="edge")
    curvature = np.abs(pad[:, 2 * k :] - pad[:, : -2 * k]) / (2 * k * DS)
    vlim = _smooth_limit(np.minimum(V_MAX, np.sqrt(A_LAT / np.maximum(curvature, 1e-6))))
    # usable forks: enough route before (history, braking) and after (future)
    ok = is_fork & (stops >= fork_before) & (stops <= route_len - fork_after)
    fr, fj = np.nonzero(ok)
    # candidate places every 4 m with room for 2 s of history and 3 s of future at top speed
    arcs = np.arange(cand_before, route_len - cand_after, 4.0)
    cr = np.repeat(np.arange(num_routes), len(arcs))
    ca = np.tile(arcs, num_routes)
    cxy = xy[cr, np.round(ca / DS).astype(np.int64)]
    origin = cxy.min(axis=0) - CELL
    nx, ny = (np.floor((cxy.max(axis=0) - origin) / CELL).astype(int) + 2).tolist()
    cc = np.floor((cxy - origin) / CELL).astype(np.int64)
    cell = cc[:, 0] * ny + cc[:, 1]
    order = np.argsort(cell, kind="stable")
    cell_start = np.concatenate([[0], np.cumsum(np.bincount(cell, minlength=nx * ny))])
    return RouteLibrary(
        net=net, xy=xy, lane=lane, vlim=vlim, stops=stops, is_fork=is_fork,
        fork_route=fr.astype(np.int64), fork_arc=stops[fr, fj],
        cand_route=cr[order], cand_arc=ca[order], cell_start=cell_start.astype(np.int64),
        grid_origin=origin, grid_shape=(int(nx), int(ny)),
    )
