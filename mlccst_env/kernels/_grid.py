"""Uniform grids (cell lists) and growable output buffers shared by every kernel.

A grid is an origin ``(ox, oy)``, a square cell side ``cell`` and a shape ``nx x ny``; cell
``(cx, cy)`` has the flat index ``cy * nx + cx``. Items are stored CSR-style: the items of cell
``g`` are ``items[start[g]:start[g + 1]]``.

Every query computes its cell range with :func:`cell_of`, which is monotone non-decreasing in
its argument (IEEE subtraction and division by a positive constant are monotone, and the clamp
is). So an item whose box overlaps a query box always shares a visited cell with it: the grids
are pure prefilters and never change a result.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

# Options of every kernel: no GIL needed, IEEE division (x / 0 gives inf / nan instead of
# raising), no fastmath (results bit-for-bit reproducible). Only the public kernels (JIT) are
# cached on disk: a cached kernel holds its helpers' machine code, so helpers are compiled
# only when a kernel is, and without the Python / C-function wrappers nothing calls
# (measured: caching helpers too, or keeping their wrappers, costs 15-25 % more cold compile
# time; numba-IR inlining ("inline": "always") costs 10x). Helpers that only read and write
# existing arrays (READ) are compiled without the reference-counting runtime: otherwise every
# array they take from a tuple is incref'd / decref'd per call (atomic calls that numba's
# refcount pruning often fails to remove after inlining; measured 2.5x on point_distance).
# Helpers that allocate (HELPER) keep it.
JIT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy",
                       "no_cfunc_wrapper": True}
HELPER: dict[str, Any] = {"cache": False, "nogil": True, "error_model": "numpy",
                          "no_cpython_wrapper": True, "no_cfunc_wrapper": True}
READ: dict[str, Any] = {**HELPER, "_nrt": False}


@njit(**READ)
def cell_of(v: float, origin: float, cell: float, n: int) -> int:
    """Cell index of coordinate ``v`` along one axis, clamped to [0, n - 1] (monotone in v;
    -inf and nan map to 0, +inf to n - 1)."""
    t = (v - origin) / cell
    if not t >= 0.0:
        return 0
    if t >= n:
        return n - 1
    return int(t)


@njit(**JIT)
def grid_shape(width: float, height: float, cell: float, max_cells: int):
    """(cell, nx, ny) covering a ``width x height`` box with cells of side >= ``cell`` and at
    most ``max_cells`` cells (the cell side is doubled until they fit). ``cell`` may be inf
    (one cell); a non-positive or nan ``cell`` is replaced by a size that fits."""
    if not cell > 0.0:
        cell = max(width, height) / max_cells
        if not cell > 0.0:
            cell = 1.0
    while True:
        tx = width / cell
        ty = height / cell
        if tx > max_cells or ty > max_cells:
            cell = max(width, height) / max_cells
            tx = width / cell
            ty = height / cell
        nx = int(tx) + 1
        ny = int(ty) + 1
        if nx * ny <= max_cells:
            return cell, nx, ny
        cell *= 2.0


@njit(**HELPER)
def point_grid(x: np.ndarray, cell: float):
    """Cell list of points ``x`` (n, 2) with cell side >= ``cell`` and <= 4n + 16 cells.

    Returns ``(ox, oy, cell, nx, ny, start (nx*ny + 1,), order (n,))``: the points of cell g
    are ``order[start[g]:start[g + 1]]``, ascending."""
    n = x.shape[0]
    if n == 0:
        return 0.0, 0.0, 1.0, 1, 1, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
    lo0, lo1 = x[0, 0], x[0, 1]
    hi0, hi1 = lo0, lo1
    for i in range(1, n):
        lo0 = min(lo0, x[i, 0])
        hi0 = max(hi0, x[i, 0])
        lo1 = min(lo1, x[i, 1])
        hi1 = max(hi1, x[i, 1])
    cell, nx, ny = grid_shape(hi0 - lo0, hi1 - lo1, cell, 4 * n + 16)
    cid = np.empty(n, dtype=np.int64)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        g = cell_of(x[i, 1], lo1, cell, ny) * nx + cell_of(x[i, 0], lo0, cell, nx)
        cid[i] = g
        start[g + 1] += 1
    for g in range(nx * ny):
        start[g + 1] += start[g]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[fill[cid[i]]] = i
        fill[cid[i]] += 1
    return lo0, lo1, cell, nx, ny, start, order


def cells_of(v: np.ndarray, origin: float, cell: float, n: int) -> np.ndarray:
    """:func:`cell_of` over an array (numpy, for the builders: the same IEEE operations)."""
    t = (np.asarray(v, dtype=np.float64) - origin) / cell
    out = np.zeros(t.shape, dtype=np.int64)
    ok = t >= 0.0
    out[ok] = np.minimum(np.floor(t[ok]), n - 1).astype(np.int64)
    return out


def box_grid(lo: np.ndarray, hi: np.ndarray, cell: float):
    """Cell list of K boxes [lo_k, hi_k] ((K, 2) each): box k is listed in every cell its box
    overlaps. Returns ``(meta (3,) [ox, oy, cell], dims (2,) [nx, ny], start, items)``. Built
    once per obstacle set, in numpy (compiling it would cost more than it ever saves)."""
    if len(lo) == 0:
        return (np.array([0.0, 0.0, 1.0]), np.array([1, 1], dtype=np.int64),
                np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64))
    ox, oy = float(lo[:, 0].min()), float(lo[:, 1].min())
    cell, nx, ny = grid_shape(float(hi[:, 0].max()) - ox, float(hi[:, 1].max()) - oy,
                              float(cell), 4 * len(lo) + 16)
    c0, c1 = cells_of(lo[:, 0], ox, cell, nx), cells_of(hi[:, 0], ox, cell, nx)
    r0, r1 = cells_of(lo[:, 1], oy, cell, ny), cells_of(hi[:, 1], oy, cell, ny)
    members: list[list[int]] = [[] for _ in range(nx * ny)]
    for k in range(len(lo)):
        for cy in range(r0[k], r1[k] + 1):
            for cx in range(c0[k], c1[k] + 1):
                members[cy * nx + cx].append(k)
    start = np.concatenate([[0], np.cumsum([len(m) for m in members])]).astype(np.int64)
    items = np.array([k for m in members for k in m], dtype=np.int64)
    return (np.array([ox, oy, cell]), np.array([nx, ny], dtype=np.int64), start, items)


def sample_grid(samples: np.ndarray, cell: float = 0.1) -> tuple:
    """Build once per obstacle set: the cell list of the boundary samples (F, 2).

    Returns the tuple ``(pts (F, 2) float64 sorted by cell, idx (F,) int64 original index of
    each sorted sample, start (G + 1,) int64, meta (3,) float64 [ox, oy, cell], dims (2,) int64
    [nx, ny])``, all fresh writable C-contiguous arrays. Any ``cell`` gives the same query
    results; about the typical query radius (0.05-0.2 m here) is fastest. At most 4F + 16
    cells (the side grows if needed).
    """
    s = np.array(samples, dtype=np.float64).reshape(-1, 2)
    if len(s) == 0:
        return (np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros(2, dtype=np.int64),
                np.array([0.0, 0.0, 1.0]), np.array([1, 1], dtype=np.int64))
    ox, oy = float(s[:, 0].min()), float(s[:, 1].min())
    cell, nx, ny = grid_shape(float(s[:, 0].max()) - ox, float(s[:, 1].max()) - oy,
                              float(cell), 4 * len(s) + 16)
    cid = cells_of(s[:, 1], oy, cell, ny) * nx + cells_of(s[:, 0], ox, cell, nx)
    order = np.argsort(cid, kind="stable").astype(np.int64)
    start = np.concatenate([[0], np.cumsum(np.bincount(cid, minlength=nx * ny))])
    return (np.ascontiguousarray(s[order]), order, start.astype(np.int64),
            np.array([ox, oy, cell]), np.array([nx, ny], dtype=np.int64))


# ---------------------------------------------------------------------- growable buffers
@njit(**HELPER)
def reserve(a: np.ndarray, rows: int) -> np.ndarray:
    """``a`` (m,) if m >= ``rows``, else a copy with max(2m, rows) entries (explicit loop: a
    slice assignment costs seconds of compile time)."""
    if rows <= a.shape[0]:
        return a
    out = np.empty(max(2 * a.shape[0], rows), dtype=a.dtype)
    for t in range(a.shape[0]):
        out[t] = a[t]
    return out


@njit(**HELPER)
def reserve2(a: np.ndarray, rows: int) -> np.ndarray:
    """:func:`reserve` for a 2-d array (m, w): grows the first axis."""
    if rows <= a.shape[0]:
        return a
    out = np.empty((max(2 * a.shape[0], rows), a.shape[1]), dtype=a.dtype)
    for t in range(a.shape[0]):
        for c in range(a.shape[1]):
            out[t, c] = a[t, c]
    return out
