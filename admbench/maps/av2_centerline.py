"""Lane centerlines as av2's map API derives them from the two boundaries, for every lane at once.

``ArgoverseStaticMap.get_lane_segment_centerline`` (av2 0.3.6, ``av2/map/map_api.py``) does not read
the archive's ``centerline``: it calls ``compute_midpoint_line`` (``av2/geometry/interpolate.py``) on
the left and right boundaries' x, y, z with ``NUM_CENTERLINE_INTERP_PTS`` = 10, which resamples each
boundary with ``interp_arc`` (10 points equally spaced in normalised chordal arc length: the bin of
each sample by ``np.digitize`` over the cumulative arc, the ends clamped to the first and last
segment, then linear interpolation inside the bin) and averages the two resampled boundaries point
by point. This module computes the same arithmetic over a whole map's CSR polylines without a loop
per lane; tests/test_av2_centerline.py compares it with av2's function on the real maps (to 1e-6 m,
in practice to a few 1e-15 m). Boundaries have at least two points here (the readers require it), so
av2's single-point branch (``compute_mid_pivot_arc``) never applies.
"""

from __future__ import annotations

import numpy as np

NUM_CENTERLINE_POINTS = 10  # av2.geometry.interpolate.NUM_CENTERLINE_INTERP_PTS


def resample_arcs(ptr: np.ndarray, points: np.ndarray, num: int = NUM_CENTERLINE_POINTS) -> np.ndarray:
    """``interp_arc(num, polyline)`` of every polyline of a CSR set: float64 [L, num, D] from
    ``ptr`` int64 [L + 1] and ``points`` float64 [P, D] (each polyline at least two points)."""
    ptr = np.asarray(ptr, dtype=np.int64)
    pts = np.asarray(points, dtype=np.float64)
    lanes = len(ptr) - 1
    lengths = np.diff(ptr)
    if lanes == 0:
        return np.zeros((0, num, pts.shape[1]))
    if lengths.min() < 2:
        raise ValueError("every polyline needs at least two points")
    # segment e joins points e and e + 1 of one polyline: drop the joins between polylines
    seg_lane = np.repeat(np.arange(lanes), lengths - 1)
    seg_start = np.delete(np.arange(len(pts) - 1), ptr[1:-1] - 1) if lanes > 1 else np.arange(len(pts) - 1)
    chord = np.linalg.norm(pts[seg_start + 1] - pts[seg_start], axis=1)
    seg_ptr = np.concatenate([[0], np.cumsum(lengths - 1)])
    total = np.add.reduceat(chord, seg_ptr[:-1])
    chord = chord / total[seg_lane]
    # cumarc per polyline: [0, c1, c1 + c2, ...], one more value than segments
    cum = np.cumsum(chord)
    cum -= np.concatenate([[0.0], cum[seg_ptr[1:-1] - 1]])[seg_lane]  # restart the sum at each polyline
    cumarc = np.insert(cum, seg_ptr[:-1], 0.0)  # [P], laid out as the points
    eq = np.linspace(0, 1, num)
    # np.digitize(eq, cumarc) (increasing bins, right=False): how many bins are <= each sample
    below = (cumarc[:, None] <= eq[None, :]).astype(np.int64)  # [P, num]
    tbins = np.add.reduceat(below, ptr[:-1], axis=0)  # [L, num]
    n = lengths[:, None]
    tbins[(tbins <= 0) | (eq[None] <= 0)] = 1
    tbins = np.where((tbins >= n) | (eq[None] >= 1), n - 1, tbins)
    lo = ptr[:-1, None] + tbins - 1  # the bin's first point, a global point index [L, num]
    seg = seg_ptr[:-1, None] + tbins - 1  # its segment, a global segment index
    with np.errstate(divide="ignore", invalid="ignore"):  # a zero-length segment gives NaN, as in av2
        s = (eq[None] - cumarc[lo]) / chord[seg]
    return pts[lo] + (pts[lo + 1] - pts[lo]) * s[..., None]


def midpoint_centerlines(left_ptr: np.ndarray, left_points: np.ndarray, right_ptr: np.ndarray,
                         right_points: np.ndarray, num: int = NUM_CENTERLINE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """av2's centerline of every lane (see the module docstring) as CSR: ``(ptr [L + 1], points [L * num, 3])``."""
    left = resample_arcs(left_ptr, left_points, num)
    right = resample_arcs(right_ptr, right_points, num)
    centre = (left + right) / 2.0
    lanes = centre.shape[0]
    return np.arange(lanes + 1, dtype=np.int64) * num, centre.reshape(lanes * num, -1)
