"""Neighbour searches on uniform grids: robot pairs and robot-sample pairs within a radius.

The inclusion test is the one ``scipy.spatial.cKDTree`` applies for p = 2: ``dx*dx + dy*dy
<= r*r`` (squared distance against the squared radius), so the kernels return exactly the
oracle's sets. Robots are binned into a cell list built inside the kernel (O(N), cells of side
>= r so neighbours are in the 3 x 3 block); samples use the grid of :func:`sample_grid`
(built once per obstacle set).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT, READ, cell_of, point_grid, reserve, reserve2

__all__ = ["pairs_within", "points_near"]

# neighbour cells must be at least r wide: a hair more, so round-off in the cell index of two
# points exactly r apart cannot put them two cells apart
_CELL_PAD = 1.0 + 1e-9


#: up to this many robots :func:`robot_grid` is one cell holding them all, in index order:
#: :func:`neighbours` then tests every later robot, the same pairs in the same order as the
#: binned grid finds, without building it (which costs more than it saves for a few robots)
DIRECT_ROBOTS = 24


@njit(**HELPER)
def robot_grid(x: np.ndarray, r: float):
    """Cell list of the robots ``x`` (n, 2) for neighbour queries within ``r``."""
    n = x.shape[0]
    if n <= DIRECT_ROBOTS:
        start = np.zeros(2, dtype=np.int64)
        start[1] = n
        return 0.0, 0.0, np.inf, np.int64(1), np.int64(1), start, np.arange(n)
    return point_grid(x, r * _CELL_PAD)


@njit(**READ)
def neighbours(x: np.ndarray, grid, i: int, r2: float, buf: np.ndarray) -> int:
    """Write the robots j > i with |x_i - x_j|^2 <= r2 into ``buf`` (n,), ascending; return
    their count. ``grid`` from :func:`robot_grid` with radius >= sqrt(r2)."""
    ox, oy, cell, nx, ny, start, order = grid
    xi, yi = x[i, 0], x[i, 1]
    cx, cy = cell_of(xi, ox, cell, nx), cell_of(yi, oy, cell, ny)
    count = 0
    for gy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
        for gx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
            g = gy * nx + gx
            for t in range(start[g], start[g + 1]):
                j = order[t]
                if j <= i:
                    continue
                dx, dy = xi - x[j, 0], yi - x[j, 1]
                if dx * dx + dy * dy <= r2:
                    buf[count] = j
                    count += 1
    for a in range(1, count):  # insertion sort: a handful of neighbours
        v = buf[a]
        b = a - 1
        while b >= 0 and buf[b] > v:
            buf[b + 1] = buf[b]
            b -= 1
        buf[b + 1] = v
    return count


@njit(**JIT)
def pairs_within(x: np.ndarray, r: float) -> np.ndarray:
    """Pairs (P, 2) int64 with ``|x_i - x_j| <= r``, i < j, sorted lexicographically, for
    ``x`` (n, 2) float64. Oracle: ``graph.range_edges`` (cKDTree.query_pairs)."""
    n = x.shape[0]
    out = np.empty((max(8 * n, 16), 2), dtype=np.int64)
    if n < 2 or not r >= 0.0:
        return out[:0].copy()
    grid = robot_grid(x, r)
    buf = np.empty(n, dtype=np.int64)
    r2 = r * r
    count = 0
    for i in range(n):
        m = neighbours(x, grid, i, r2, buf)
        out = reserve2(out, count + m)
        for t in range(m):
            out[count, 0] = i
            out[count, 1] = buf[t]
            count += 1
    return out[:count].copy()


@njit(**READ)
def sample_cells(qx: float, qy: float, r: float, sgrid):
    """Cell range (c0, c1, r0, r1) of the sample grid covering the disc of radius ``r`` about
    (qx, qy), padded so round-off cannot lose a sample at distance exactly r."""
    meta, dims = sgrid[3], sgrid[4]
    pad = r * _CELL_PAD + 1e-12
    ox, oy, cell, nx, ny = meta[0], meta[1], meta[2], dims[0], dims[1]
    return (cell_of(qx - pad, ox, cell, nx), cell_of(qx + pad, ox, cell, nx),
            cell_of(qy - pad, oy, cell, ny), cell_of(qy + pad, oy, cell, ny))


@njit(**JIT)
def points_near(x: np.ndarray, sgrid, r: float):
    """Robot-sample pairs within ``r``: ``(i (P,), o (P,), dist (P,))`` with robot i, sample o
    (index into the original samples) and their distance, for every pair with
    ``dx*dx + dy*dy <= r*r``. Ordered by robot, then by cell. Oracle:
    ``cKDTree(x).sparse_distance_matrix(cKDTree(samples), r, output_type="ndarray")``.
    """
    pts, idx, start, nx = sgrid[0], sgrid[1], sgrid[2], sgrid[4][0]
    cap = max(4 * x.shape[0], 16)
    oi = np.empty(cap, dtype=np.int64)
    oo = np.empty(cap, dtype=np.int64)
    od = np.empty(cap)
    count = 0
    r2 = r * r
    if pts.shape[0] == 0 or not r >= 0.0:
        return oi[:0].copy(), oo[:0].copy(), od[:0].copy()
    for i in range(x.shape[0]):
        xi, yi = x[i, 0], x[i, 1]
        c0, c1, r0, r1 = sample_cells(xi, yi, r, sgrid)
        for cy in range(r0, r1 + 1):
            for g in range(cy * nx + c0, cy * nx + c1 + 1):
                for t in range(start[g], start[g + 1]):
                    dx, dy = xi - pts[t, 0], yi - pts[t, 1]
                    d2 = dx * dx + dy * dy
                    if d2 <= r2:
                        if count == oi.shape[0]:
                            oi, oo, od = reserve(oi, count + 1), reserve(oo, count + 1), \
                                reserve(od, count + 1)
                        oi[count], oo[count], od[count] = i, idx[t], math.sqrt(d2)
                        count += 1
    return oi[:count].copy(), oo[:count].copy(), od[:count].copy()
