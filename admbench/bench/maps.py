"""Timings of the map reader (``admbench maps bench``): load, lane box query, drivable-area test.

Each query timing is printed beside the baseline measured in the same run: the official rule
applied to the whole bbox table once per point (what argoverse-api does), with the same points.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np

from admbench.maps.hdmap import load_city
from admbench.scene.contract import RADIUS


def _best(fn, repeats: int, inner: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t) / inner)
    return best


def _official_per_point(bboxes: np.ndarray, pts: np.ndarray, r: float) -> None:
    b = bboxes
    for x, y in pts.tolist():
        qx0, qx1, qy0, qy1 = x - r, x + r, y - r, y + r
        x_in = ((qx0 <= b[:, 2]) & (b[:, 2] <= qx1)) | ((qx0 <= b[:, 0]) & (b[:, 0] <= qx1)) | (
            (b[:, 0] <= qx0) & (qx0 <= qx1) & (qx1 <= b[:, 2]))
        y_in = ((qy0 <= b[:, 3]) & (b[:, 3] <= qy1)) | ((qy0 <= b[:, 1]) & (b[:, 1] <= qy1)) | (
            (b[:, 1] <= qy0) & (qy0 <= qy1) & (qy1 <= b[:, 3]))
        np.flatnonzero(x_in & y_in)


def machine() -> str:
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor() or "unknown CPU"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{cpu}, {os.cpu_count()} cores, load average {load:.2f}, numpy {np.__version__}"


def run(root: str | Path, city: str, radius: float = RADIUS, seed: int = 0, quick: bool = False) -> list[str]:
    """Measure and return report lines (best of several repeats, single thread; ``quick``: 1/20 the loops)."""
    scale = 20 if quick else 1
    loads = []
    for _ in range(3):
        t = time.perf_counter()
        cm = load_city(root, city)
        loads.append(time.perf_counter() - t)
    lines = [f"machine: {machine()}",
             f"{city}: load_city {min(loads):.3f} s best of 3 ({cm.num_lanes:,} lanes, {cm.num_nodes:,} nodes)"]
    rng = np.random.default_rng(seed)
    for n in (1, 30, 300):
        rows = rng.integers(0, cm.num_lanes, n)
        pts = cm.centerline_points[cm.centerline_ptr[rows]] + rng.normal(0, 5, (n, 2))
        found = len(cm.lane_rows_in_boxes(pts, radius)[1])
        grid = _best(lambda pts=pts: cm.lane_rows_in_boxes(pts, radius), 5, max(1, 2000 // n // scale))
        base = _best(lambda pts=pts: _official_per_point(cm.bboxes, pts, radius), 3, max(1, 60 // n // scale))
        lines.append(f"  lane_rows_in_boxes {n:>3} points r={radius:g}: {grid * 1e6:8.0f} us "
                     f"(official rule per point: {base * 1e6:8.0f} us, x{base / grid:.0f}); {found / n:.0f} lanes/point")
    pts = rng.uniform(cm.bboxes[:, :2].min(0), cm.bboxes[:, 2:].max(0), (1500, 2))
    da = _best(lambda: cm.on_drivable_area(pts), 5, max(1, 100 // scale))
    lines.append(f"  on_drivable_area 1500 points: {da * 1e6:.0f} us")
    return lines
