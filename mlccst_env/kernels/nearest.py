"""The observation kernel, compiled: each robot's k nearest robots and boundary samples.

Oracle (``tests/oracles.py``: :func:`build_observations`, cKDTree k-nearest robots and
boundary samples, ties broken by index).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._grid import JIT, READ, cell_of, point_grid

__all__ = ["observations"]

# k-nearest searches switch from all pairs to a cell list above this many points
_BRUTE_MAX = 48


@njit(**READ)
def _offer(d2: float, t: int, ids: np.ndarray, k: int, count: int, best_d: np.ndarray,
           best_t: np.ndarray) -> int:
    """Insert row t at squared distance d2 into the sorted top-k lists (order: distance, then
    ``ids[t]``); return the new count."""
    if count == k:
        last = best_t[k - 1]
        if d2 > best_d[k - 1] or (d2 == best_d[k - 1] and ids[t] > ids[last]):
            return count
    pos = count if count < k else k - 1
    while pos > 0 and (best_d[pos - 1] > d2
                       or (best_d[pos - 1] == d2 and ids[best_t[pos - 1]] > ids[t])):
        best_d[pos] = best_d[pos - 1]
        best_t[pos] = best_t[pos - 1]
        pos -= 1
    best_d[pos] = d2
    best_t[pos] = t
    return min(count + 1, k)


@njit(**READ)
def _box_d2(px: float, py: float, x0: float, x1: float, y0: float, y1: float) -> float:
    dx = max(x0 - px, 0.0, px - x1)
    dy = max(y0 - py, 0.0, py - y1)
    return dx * dx + dy * dy


@njit(**READ)
def _nearest(px: float, py: float, k: int, skip: int, pts: np.ndarray, ids: np.ndarray,
             start: np.ndarray, ox: float, oy: float, cell: float, nx: int, ny: int,
             best_d: np.ndarray, best_t: np.ndarray) -> int:
    """The k rows of ``pts`` (P, 2) nearest (px, py), skipping the row whose id is ``skip``;
    ``pts`` is listed by cell (cell g holds rows ``start[g]:start[g + 1]``) and ``ids`` (P,)
    breaks ties. Searches growing squares of cells around the query's cell until the k-th
    distance is below the distance to every cell outside the square (the four slabs of the
    grid beyond its sides, so a query far outside the grid stops as early as one inside).
    Writes squared distances / rows to ``best_d`` / ``best_t``; returns how many were found."""
    cx, cy = cell_of(px, ox, cell, nx), cell_of(py, oy, cell, ny)
    gx1, gy1 = ox + nx * cell, oy + ny * cell
    count = np.int64(0)  # typed, not Literal[int](0): one _offer compile
    ring = 0
    while True:
        for gy in range(max(cy - ring, 0), min(cy + ring, ny - 1) + 1):
            edge_row = gy == cy - ring or gy == cy + ring
            for gx in range(max(cx - ring, 0), min(cx + ring, nx - 1) + 1):
                if not edge_row and gx != cx - ring and gx != cx + ring:
                    continue
                g = gy * nx + gx
                for t in range(start[g], start[g + 1]):
                    if ids[t] == skip:
                        continue
                    dx, dy = pts[t, 0] - px, pts[t, 1] - py
                    count = _offer(dx * dx + dy * dy, t, ids, k, count, best_d, best_t)
        lo_x, hi_x, lo_y, hi_y = cx - ring, cx + ring, cy - ring, cy + ring
        bound = np.inf  # squared distance to the nearest cell not yet searched
        if hi_x < nx - 1:
            bound = min(bound, _box_d2(px, py, ox + (hi_x + 1) * cell, gx1, oy, gy1))
        if lo_x > 0:
            bound = min(bound, _box_d2(px, py, ox, ox + lo_x * cell, oy, gy1))
        if hi_y < ny - 1:
            bound = min(bound, _box_d2(px, py, ox, gx1, oy + (hi_y + 1) * cell, gy1))
        if lo_y > 0:
            bound = min(bound, _box_d2(px, py, ox, gx1, oy, oy + lo_y * cell))
        if bound == np.inf:
            return count
        # (1 - 1e-9): a point on a cell border may be binned into the next cell by round-off
        if count == k and best_d[k - 1] < bound * (1.0 - 1e-9):
            return count
        ring += 1


@njit(**READ)
def _brute_nearest(px, py, k, skip, pts, ids, best_d, best_t) -> int:
    count = np.int64(0)  # typed, not Literal[int](0): one _offer compile
    for t in range(pts.shape[0]):
        if t == skip:
            continue
        dx, dy = pts[t, 0] - px, pts[t, 1] - py
        count = _offer(dx * dx + dy * dy, t, ids, k, count, best_d, best_t)
    return count


@njit(**JIT)
def observations(x: np.ndarray, groups: np.ndarray, m: int, targets: np.ndarray,
                 wp: np.ndarray, edges: np.ndarray, sgrid, k: int, ko: int) -> np.ndarray:
    """Observations (N, 6 + M + 5k + 3ko) float32 (layout: ``envs.observation``): own
    position, one-hot subgroup, vectors to the target and the waypoint ``wp``, the k nearest
    robots (dx, dy, valid, same subgroup, LOS edge in ``edges``, lexicographic), the ko
    nearest boundary samples of ``sgrid`` (:func:`~._grid.sample_grid`) (dx, dy, valid);
    padded rows zero. Nearest: by distance, ties by index."""
    n = x.shape[0]
    dim = 6 + m + 5 * k + 3 * ko
    out = np.zeros((n, dim), dtype=np.float32)
    kk = min(k, n - 1)
    best_d = np.empty(max(k, ko, 1))
    best_t = np.empty(max(k, ko, 1), dtype=np.int64)
    key = np.empty(edges.shape[0], dtype=np.int64)
    for e in range(edges.shape[0]):
        key[e] = edges[e, 0] * n + edges[e, 1]
    everyone = np.arange(n)
    use_grid = n > _BRUTE_MAX and kk > 0
    ox, oy, cell, nx, ny, start, order = point_grid(x if use_grid else x[:0], 0.0)
    gpts = np.empty((order.shape[0], 2))
    for t in range(order.shape[0]):
        gpts[t, 0], gpts[t, 1] = x[order[t], 0], x[order[t], 1]
    spts, sids, sstart, smeta, sdims = sgrid
    kp = min(ko, spts.shape[0])
    nb0 = 6 + m
    op0 = 6 + m + 5 * k
    for i in range(n):
        row = out[i]
        row[0], row[1] = x[i, 0], x[i, 1]
        row[2 + groups[i]] = 1.0
        row[2 + m], row[3 + m] = targets[i, 0] - x[i, 0], targets[i, 1] - x[i, 1]
        row[4 + m], row[5 + m] = wp[i, 0] - x[i, 0], wp[i, 1] - x[i, 1]
        if kk > 0:
            if use_grid:
                got = _nearest(x[i, 0], x[i, 1], kk, i, gpts, order, start, ox, oy, cell, nx,
                               ny, best_d, best_t)
            else:
                got = _brute_nearest(x[i, 0], x[i, 1], kk, i, x, everyone, best_d, best_t)
            for t in range(got):
                j = order[best_t[t]] if use_grid else best_t[t]
                c = nb0 + 5 * t
                row[c] = x[j, 0] - x[i, 0]
                row[c + 1] = x[j, 1] - x[i, 1]
                row[c + 2] = 1.0
                row[c + 3] = 1.0 if groups[j] == groups[i] else 0.0
                pair = min(i, j) * n + max(i, j)
                q, hi = 0, key.shape[0]  # np.searchsorted(key, pair): numba's own loop
                while q < hi:
                    mid = q + ((hi - q) >> 1)
                    if key[mid] < pair:
                        q = mid + 1
                    else:
                        hi = mid
                row[c + 4] = 1.0 if q < key.shape[0] and key[q] == pair else 0.0
        if kp > 0:
            got = _nearest(x[i, 0], x[i, 1], kp, np.int64(-1), spts, sids, sstart, smeta[0],
                           smeta[1], smeta[2], sdims[0], sdims[1], best_d, best_t)
            for t in range(got):
                c = op0 + 3 * t
                row[c] = spts[best_t[t], 0] - x[i, 0]
                row[c + 1] = spts[best_t[t], 1] - x[i, 1]
                row[c + 2] = 1.0
    return out
