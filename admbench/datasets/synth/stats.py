"""Read-back measurements of an Argoverse 1 root (synthetic or real), from its files alone.

Two numbers say whether the synthetic city makes forecasting non-trivial, and both are computed
here from the CSVs and map files (through the project's own readers), never from the generator's
internal state, so they can be compared with the real pack:

- the constant-velocity FDE: the AGENT's last observed velocity (steps 18 -> 19, real
  timestamps) extrapolated to step 49; K = 1, so this is also its minFDE;
- the fork share: the share of AGENTs whose path from step 19 to step 49 crosses a lane joint
  where the lane left behind has two or more successors (a junction with >= 2 exits), with the
  lane under each position matched by distance (<= 2 m) and heading (< 60 deg).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from admbench.datasets.argoverse1.csv_reader import read_scenario
from admbench.maps.hdmap import CityMap, HDMap
from admbench.scene.splits import split_name


def cv_fde(timestamps: np.ndarray, track: np.ndarray) -> float:
    """FDE (m) at step 49 of the constant-velocity extrapolation of steps 18 -> 19."""
    v = (track[19] - track[18]) / (timestamps[19] - timestamps[18])
    pred = track[19] + v * (timestamps[49] - timestamps[19])
    return float(np.linalg.norm(pred - track[49]))


def _padded_centerlines(cm: CityMap) -> tuple[np.ndarray, np.ndarray]:
    counts = np.diff(cm.centerline_ptr)
    width = int(counts.max())
    pos = np.minimum(np.arange(width)[None, :], counts[:, None] - 1) + cm.centerline_ptr[:-1, None]
    return cm.centerline_points[pos], counts  # [L, W, 2] (last point repeated), [L]


def lanes_under(cm: CityMap, padded: np.ndarray, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Table row of the lane under each point (-1 if none within 2 m with heading within 60 deg)."""
    q, rows = cm.lane_rows_in_boxes(xy, 2.0)
    if len(q) == 0:
        return np.full(len(xy), -1, dtype=np.int64)
    a, b = padded[rows, :-1], padded[rows, 1:]  # [M, W-1, 2]
    d = b - a
    seg_len2 = np.maximum((d * d).sum(-1), 1e-12)
    p = xy[q][:, None, :]
    t = np.clip(((p - a) * d).sum(-1) / seg_len2, 0.0, 1.0)
    dist = np.linalg.norm(a + d * t[..., None] - p, axis=-1)
    dist = np.where((d * d).sum(-1) > 1e-12, dist, np.inf)
    k = dist.argmin(axis=1)
    best = dist[np.arange(len(q)), k]
    seg_heading = np.arctan2(d[np.arange(len(q)), k, 1], d[np.arange(len(q)), k, 0])
    turn = np.abs((seg_heading - heading[q] + np.pi) % (2 * np.pi) - np.pi)
    score = np.where((best <= 2.0) & (turn < np.deg2rad(60)), best, np.inf)
    out = np.full(len(xy), -1, dtype=np.int64)
    order = np.lexsort((score, q))  # per query, best score first
    first = np.ones(len(order), dtype=bool)
    first[1:] = q[order][1:] != q[order][:-1]
    pick = order[first & np.isfinite(score[order])]
    out[q[pick]] = rows[pick]
    return out


def passes_fork(cm: CityMap, padded: np.ndarray, track: np.ndarray) -> bool:
    """Does the track from step 19 on cross a joint out of a lane with >= 2 successors?"""
    pts = track[18:]
    d = np.diff(pts, axis=0)
    moving = np.linalg.norm(d, axis=1) > 0.05
    if not moving.any():
        return False
    heading = np.arctan2(d[:, 1], d[:, 0])
    xy = pts[1:][moving]
    rows = lanes_under(cm, padded, xy, heading[moving])
    rows = rows[rows >= 0]
    if len(rows) < 2:
        return False
    change = np.flatnonzero(rows[1:] != rows[:-1])
    for i in change:
        succ = cm.successors(int(rows[i]))
        if len(succ) >= 2 and cm.lane_ids[rows[i + 1]] in succ:
            return True
    return False


def measure_root(root: Path, split: str = "val", maps_dir: Path | None = None, limit: int | None = None) -> dict:
    """CV FDE of the AGENT and the fork share over the CSVs of ``root/split/data`` (50-step splits)."""
    root = Path(root)
    files = sorted((root / split / "data").glob("*.csv"), key=lambda p: int(p.stem))[:limit]
    hd = HDMap(maps_dir or root / "map_files")
    padded: dict[str, np.ndarray] = {}
    fde, fork = [], []
    for f in files:
        scene = read_scenario(f, split=split_name(split))
        track = scene.positions[scene.agent_index]
        fde.append(cv_fde(scene.timestamps, track))
        cm = hd.city(scene.city)
        if scene.city not in padded:
            padded[scene.city] = _padded_centerlines(cm)[0]
        fork.append(passes_fork(cm, padded[scene.city], track))
    fde_a = np.asarray(fde)
    return {
        "scenes": len(files),
        "cv_fde_mean": float(fde_a.mean()),
        "cv_fde_median": float(np.median(fde_a)),
        "cv_fde_p90": float(np.percentile(fde_a, 90)),
        "fork_share": float(np.mean(fork)),
    }
