"""A uniform-grid index over lane bounding boxes that answers argoverse-api's box query exactly.

The official ``get_lane_ids_in_xy_bbox(x, y, city, r)`` compares the query square
``[x - r, x + r] x [y - r, y + r]`` with every row of the halluc bbox table
(utils/manhattan_search.py): a box overlaps when, along each axis, its max lies in the query
range, or its min does, or it contains the query range - touching counts. For a well-formed box
(min <= max, checked at load) that is exactly ``qmin <= qmax and bmin <= qmax and bmax >= qmin``,
the test applied here to every candidate, in float64 with the same ``x - r`` / ``x + r`` roundings,
so the result equals the official one bit for bit.

Candidates come from a grid: a box is listed in every cell its range covers, a query visits every
cell its square covers. The cell of a coordinate is ``floor((v - origin) / cell)``, clipped to the
grid; that map is monotone in ``v``, so ``bmax >= qmin`` implies ``cell(bmax) >= cell(qmin)`` (and
likewise for the min side): every overlapping box shares a cell with the query, even on edges and
for points outside the grid. A (query, box) pair is kept only in the first cell the two share,
so there are no duplicates to remove. Everything is vectorised over all queries at once.
"""

from __future__ import annotations

import numpy as np

DEFAULT_CELL_SIZE = 25.0
"""Metres. With a 50 m radius a query visits about 5 x 5 cells; lanes span 1-3 cells."""

_MAX_PAIRS_PER_CHUNK = 1 << 18


def overlaps_official(bboxes: np.ndarray, qmin_x: float, qmin_y: float, qmax_x: float, qmax_y: float) -> np.ndarray:
    """The official per-row rule, written out literally (reference for tests and tiny maps)."""
    x1, y1, x2, y2 = bboxes[:, 0], bboxes[:, 1], bboxes[:, 2], bboxes[:, 3]
    x_in = (
        ((qmin_x <= x2) & (x2 <= qmax_x))
        | ((qmin_x <= x1) & (x1 <= qmax_x))
        | ((x1 <= qmin_x) & (qmin_x <= qmax_x) & (qmax_x <= x2))
    )
    y_in = (
        ((qmin_y <= y2) & (y2 <= qmax_y))
        | ((qmin_y <= y1) & (y1 <= qmax_y))
        | ((y1 <= qmin_y) & (qmin_y <= qmax_y) & (qmax_y <= y2))
    )
    return x_in & y_in


class LaneBoxIndex:
    """Grid buckets over [L, 4] ``[xmin, ymin, xmax, ymax]`` boxes (finite, min <= max)."""

    def __init__(self, bboxes: np.ndarray, cell_size: float = DEFAULT_CELL_SIZE) -> None:
        self.bboxes = np.ascontiguousarray(bboxes, dtype=np.float64)
        self.cell_size = float(cell_size)
        n = len(self.bboxes)
        if n == 0:
            self.origin = np.zeros(2)
            self.shape = (1, 1)
        else:
            self.origin = self.bboxes[:, :2].min(axis=0)
            top = self.bboxes[:, 2:].max(axis=0)
            self.shape = tuple(int(v) + 1 for v in np.floor((top - self.origin) / self.cell_size))
        bx0, bx1 = self._cells(self.bboxes[:, 0], 0), self._cells(self.bboxes[:, 2], 0)
        by0, by1 = self._cells(self.bboxes[:, 1], 1), self._cells(self.bboxes[:, 3], 1)
        nx = bx1 - bx0 + 1
        counts = nx * (by1 - by0 + 1)
        box = np.repeat(np.arange(n, dtype=np.int64), counts)
        local = np.arange(counts.sum(), dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
        cell = (by0[box] + local // nx[box]) * self.shape[0] + bx0[box] + local % nx[box]
        order = np.argsort(cell, kind="stable")  # rows stay ascending within a cell
        self.cell_rows = box[order]
        self.cell_ptr = np.zeros(self.shape[0] * self.shape[1] + 1, dtype=np.int64)
        np.cumsum(np.bincount(cell, minlength=self.shape[0] * self.shape[1]), out=self.cell_ptr[1:])
        # per entry: is this cell in the box's first column / row (for the no-duplicates rule)
        cell = cell[order]
        self.entry_first_x = bx0[self.cell_rows] == cell % self.shape[0]
        self.entry_first_y = by0[self.cell_rows] == cell // self.shape[0]
        self.entry_boxes = self.bboxes[self.cell_rows]
        self._lo = np.concatenate([self.origin, self.origin])
        self._hi = np.array([self.shape[0] - 1, self.shape[1] - 1] * 2, dtype=np.float64)

    def _cells(self, v: np.ndarray, axis: int) -> np.ndarray:
        """Monotone coordinate -> cell map, clipped to the grid (NaN must be filtered before)."""
        c = np.floor((v - self.origin[axis]) / self.cell_size)
        return np.clip(c, 0, self.shape[axis] - 1).astype(np.int64)

    def query(self, xy: np.ndarray, radius: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (query index, box row) for every overlap, sorted by query then row.

        ``radius``: a scalar, one per query [Q], or one per query and axis [Q, 2] (the half-widths
        of a query rectangle: how a caller states float32-rounded official bounds exactly)."""
        qmin, qmax, live = query_squares(xy, radius)
        if len(live) == 0 or len(self.bboxes) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        # the same monotone map as _cells, for [xmin, ymin, xmax, ymax] of all queries at once
        c = np.concatenate([qmin[live], qmax[live]], axis=1)
        c -= self._lo
        c /= self.cell_size
        np.floor(c, out=c)
        np.maximum(c, 0.0, out=c)
        np.minimum(c, self._hi, out=c)
        c = c.astype(np.int64)
        qx0, qy0, qx1, qy1 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
        ncell = (qx1 - qx0 + 1) * (qy1 - qy0 + 1)
        wide = ncell > len(self.bboxes)  # more cells to visit than boxes: compare with every box
        if wide.any():
            q_all, r_all = self._query_all(live[wide], qmin[live[wide]], qmax[live[wide]])
            keep = ~wide
            q_grid, r_grid = self._query_grid(live[keep], qmin[live[keep]], qmax[live[keep]],
                                              qx0[keep], qx1[keep], qy0[keep], qy1[keep], ncell[keep])
            key = np.sort(np.concatenate([q_all, q_grid]) * len(self.bboxes) + np.concatenate([r_all, r_grid]))
            return key // len(self.bboxes), key % len(self.bboxes)
        return self._query_grid(live, qmin[live], qmax[live], qx0, qx1, qy0, qy1, ncell)

    def _query_all(self, qid, qmin, qmax) -> tuple[np.ndarray, np.ndarray]:
        return pairs_all(self.bboxes, qid, qmin, qmax)

    def _query_grid(self, qid, qmin, qmax, qx0, qx1, qy0, qy1, ncell) -> tuple[np.ndarray, np.ndarray]:
        if len(qid) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        if ncell.sum() <= _MAX_PAIRS_PER_CHUNK:
            return self._query_chunk(qid, qmin, qmax, qx0, qx1, qy0, qy1)
        # chunk by visited cells so that a few huge-radius queries cannot blow up memory
        csum = np.cumsum(ncell)
        cuts = np.searchsorted(csum, np.arange(1, int(csum[-1] // _MAX_PAIRS_PER_CHUNK) + 1) * _MAX_PAIRS_PER_CHUNK) + 1
        edges = np.unique(np.concatenate([[0], np.minimum(cuts, len(qid)), [len(qid)]]))
        out_q, out_r = [], []
        for start, stop in zip(edges[:-1], edges[1:]):
            s = slice(start, stop)
            q, rows = self._query_chunk(qid[s], qmin[s], qmax[s], qx0[s], qx1[s], qy0[s], qy1[s])
            out_q.append(q)
            out_r.append(rows)
        return np.concatenate(out_q), np.concatenate(out_r)

    def _query_chunk(self, qid, qmin, qmax, qx0, qx1, qy0, qy1) -> tuple[np.ndarray, np.ndarray]:
        nxq = qx1 - qx0 + 1
        ncell = nxq * (qy1 - qy0 + 1)
        qrep = np.repeat(np.arange(len(qid)), ncell)
        local = np.arange(ncell.sum(), dtype=np.int64) - np.repeat(np.cumsum(ncell) - ncell, ncell)
        dx = local % nxq[qrep]
        dy = local // nxq[qrep]
        cell = (qy0[qrep] + dy) * self.shape[0] + qx0[qrep] + dx
        start = self.cell_ptr[cell]
        lens = self.cell_ptr[cell + 1] - start
        pair = np.repeat(np.arange(len(cell)), lens)
        idx = np.arange(lens.sum(), dtype=np.int64) - np.repeat(np.cumsum(lens) - lens, lens) + start[pair]
        q = qrep[pair]
        # keep each (query, box) once, in the first cell both ranges share: a cell is the first shared
        # column when it is the query's first column or the box's (and likewise for rows)
        keep = ((dx == 0)[pair] | self.entry_first_x[idx]) & ((dy == 0)[pair] | self.entry_first_y[idx])
        q, idx = q[keep], idx[keep]
        b = self.entry_boxes[idx]
        lo, hi = qmin[q], qmax[q]
        hit = (b[:, 0] <= hi[:, 0]) & (b[:, 2] >= lo[:, 0]) & (b[:, 1] <= hi[:, 1]) & (b[:, 3] >= lo[:, 1])
        rows = self.cell_rows[idx]
        key = np.sort(q[hit] * len(self.bboxes) + rows[hit])
        return qid[key // len(self.bboxes)], key % len(self.bboxes)


def query_squares(xy: np.ndarray, radius: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """float64 ``xy - r`` and ``xy + r`` [Q, 2] of the official query squares, and the queries whose
    square is not empty (official: an empty or NaN square finds nothing). ``radius`` as in
    :meth:`LaneBoxIndex.query`."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    r = np.asarray(radius, dtype=np.float64)
    r = np.broadcast_to(r[:, None] if r.ndim == 1 else r, (len(xy), 2))
    qmin = xy - r
    qmax = xy + r
    return qmin, qmax, np.flatnonzero(np.all(qmin <= qmax, axis=1))


def pairs_all(bboxes: np.ndarray, qid: np.ndarray, qmin: np.ndarray, qmax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The overlap test of queries ``qid`` (ascending; bounds ``qmin``/``qmax``) against every box,
    in chunks of queries: (query, row) pairs sorted by query then row."""
    b = bboxes
    step = max(1, _MAX_PAIRS_PER_CHUNK // max(1, len(b)))
    out_q, out_r = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for s in range(0, len(qid), step):
        lo, hi = qmin[s:s + step, None, :], qmax[s:s + step, None, :]
        hit = (b[None, :, 0] <= hi[..., 0]) & (b[None, :, 2] >= lo[..., 0]) & \
            (b[None, :, 1] <= hi[..., 1]) & (b[None, :, 3] >= lo[..., 1])
        qi, ri = np.nonzero(hit)
        out_q.append(qid[s + qi])
        out_r.append(ri.astype(np.int64))
    return np.concatenate(out_q), np.concatenate(out_r)


def query_all(bboxes: np.ndarray, xy: np.ndarray, radius: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``LaneBoxIndex(bboxes).query(xy, radius)`` gives, without building the grid: every
    query against every box (cheaper for the few hundred lanes of an Argoverse 2 scenario map)."""
    qmin, qmax, live = query_squares(xy, radius)
    if len(live) == 0 or len(bboxes) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return pairs_all(np.ascontiguousarray(bboxes, dtype=np.float64), live, qmin[live], qmax[live])


def rows_of_ids(lane_ids: np.ndarray, order: np.ndarray, wanted: np.ndarray | list[int] | int, *,
                strict: bool, where: str) -> np.ndarray:
    """Rows of ``wanted`` lane ids in a table whose ``lane_ids[order]`` is sorted (vectorised; one
    definition for the AV1 city map and the AV2 scenario map). Unknown ids raise KeyError naming
    ``where``, or give -1 if not strict."""
    ids = np.asarray(wanted, dtype=np.int64)
    if len(lane_ids) == 0:
        if strict and ids.size:
            raise KeyError(f"lane id {ids.ravel()[0]} is not in {where}")
        return np.full(ids.shape, -1, dtype=np.int64)
    srt = lane_ids[order]
    pos = np.minimum(np.searchsorted(srt, ids), len(srt) - 1)
    found = srt[pos] == ids
    if strict and not found.all():
        raise KeyError(f"lane id {ids[~found].ravel()[0]} is not in {where}")
    return np.where(found, order[pos], -1)
