r"""Barrier rows of the filter's QP in one pass, the speed-limit pruning applied on the fly.

Oracle: ``shield.barriers`` (``safety_rows``, ``obstacle_rows``, ``wall_rows``,
``range_rows``, ``los_rows``, then ``build_rows``), i.e. the rows ``ci . u_i + cj . u_j <= b``
of the table in that module's docstring, built only inside the same search radii
(``_pair_radius``, ``_point_radius``, ``los_search_radius``) and dropped when implied,
``support_U(ci) + support_U(cj) <= b``, before they are stored. The kernel returns the same
set of rows (order differs: safety, obstacle, wall, range, LOS, each in grid order).

Row parameters are packed once per filter with :func:`row_params`; the speed set with
:func:`speed_args`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT, READ, reserve2
from ._primitives import edge_frame, los_gradients, los_value
from .pairs import neighbours, robot_grid, sample_cells

__all__ = ["ROW_PARAMS", "barrier_rows", "row_params", "speed_args"]

SAFETY, OBSTACLE, WALL, RANGE, LOS = 0, 1, 2, 3, 4  # barriers.KIND_NAMES codes
ROW_PARAMS = ("r_safe", "r_obs", "r_comm", "gamma", "u_max", "range_margin", "r_wall",
              "lo_x", "lo_y", "hi_x", "hi_y")


def row_params(r_safe: float, r_obs: float, r_comm: float, gamma: float, u_max: float,
               range_margin: float = 0.0, r_wall: float = 0.0, workspace=None) -> np.ndarray:
    """The scalars (11,) float64 of :func:`barrier_rows`, in :data:`ROW_PARAMS` order.

    ``r_obs`` is the sample radius (``ShieldParams.r_obs_samples`` in the filter);
    ``workspace`` the (2, 2) box [lo, hi] of the wall rows (zeros when None: pass
    ``wall=False`` then)."""
    ws = np.zeros((2, 2)) if workspace is None else np.asarray(workspace, dtype=float)
    return np.array([r_safe, r_obs, r_comm, gamma, u_max, range_margin, r_wall,
                     ws[0, 0], ws[0, 1], ws[1, 0], ws[1, 1]], dtype=float)


def speed_args(speed) -> tuple[float, np.ndarray]:
    """(box, vertices (n, 2) float64) of a ``barriers.SpeedSet``: ``box`` > 0 is the box's
    half-width (support = box (|c_x| + |c_y|)); 0 selects the polygon (max_k c . v_k)."""
    box = speed.box
    verts = np.ascontiguousarray(speed.vertices, dtype=np.float64)
    return (float(box) if box is not None else 0.0), verts


@njit(**READ)
def support(cx, cy, box, verts) -> float:
    """``SpeedSet.support`` of one row c: max over U of c . u."""
    if box > 0.0:
        return box * (abs(cx) + abs(cy))
    s = cx * verts[0, 0] + cy * verts[0, 1]
    for k in range(1, verts.shape[0]):
        s = max(s, cx * verts[k, 0] + cy * verts[k, 1])
    return s


@njit(**READ)
def _put(fv, iv, count, ci0, ci1, cj0, cj1, b, i, j, kind, edge, sample, drop, box, verts):
    """Store one row at ``count`` (the caller reserved room) unless ``drop`` and it is implied;
    return the new count."""
    if drop:
        s = support(ci0, ci1, box, verts)
        if j >= 0:
            s = s + support(cj0, cj1, box, verts)
        if s <= b:
            return count
    fv[count, 0], fv[count, 1], fv[count, 2], fv[count, 3], fv[count, 4] = ci0, ci1, cj0, cj1, b
    iv[count, 0], iv[count, 1], iv[count, 2], iv[count, 3], iv[count, 4] = i, j, kind, edge, sample
    return count + 1


@njit(**READ)
def _cells_load(c0, c1, q0, q1, nx, start) -> int:
    """Number of samples in the cells [c0, c1] x [q0, q1] (room to reserve before a scan)."""
    m = 0
    for cy in range(q0, q1 + 1):
        m += start[cy * nx + c1 + 1] - start[cy * nx + c0]
    return m


@njit(**READ)
def _los_radius(length, delta, u_max, gamma, margin, exact) -> float:
    """``barriers.los_search_radius`` for one edge."""
    big_l = max(length, 1e-9)
    c = 2 * u_max * max(2.0 / big_l, 1.0 / delta)
    k = 2 * u_max * (2.0 / big_l + 0.5 / delta + 2 * delta / (big_l * big_l)) if exact else 0.0
    a = gamma - k
    if not a > 0:
        return np.inf
    rho = (c + math.sqrt(c * c + 4 * a * (gamma + margin))) / (2 * a)
    return rho * max(0.5 * big_l, delta)


@njit(**JIT)
def barrier_rows(x: np.ndarray, edges: np.ndarray, delta_e: np.ndarray, margin_e: np.ndarray,
                 sgrid, rp: np.ndarray, box: float, verts: np.ndarray, wall: bool, los: bool,
                 exact: bool, prune: bool, keep_implied: bool = False):
    """All rows of one QP: ``(i, ci, j, cj, b, kind, edge, sample)``.

    Inputs: ``x`` (N, 2) float64; ``edges`` (T, 2) int64 the enforced edges (range rows, and
    LOS rows when ``los``), ``delta_e``, ``margin_e`` (T,) float64 their thickness and LOS
    margin; ``sgrid`` the boundary samples (:func:`sample_grid`); ``rp`` (:func:`row_params`,
    with the workspace of the wall rows, built when ``wall``); ``box, verts``
    (:func:`speed_args`); ``exact`` the LOS derivative ("exact", else "paper"); ``prune``:
    search radii and implied rows dropped (else every row, O(N^2 + N F + T F));
    ``keep_implied``: with ``prune``, keep the implied rows found within the radii (the
    oracle's row tables before ``build_rows``; for tests and diagnostics).

    Outputs (R rows): ``i``, ``j`` (R,) int64 (``j = -1`` single-robot rows), ``ci``, ``cj``
    (R, 2), ``b`` (R,), ``kind`` (R,) int8 (``barriers.KIND_NAMES``), ``edge`` (R,) int64 (index
    into ``edges`` or -1), ``sample`` (R,) int64 (boundary sample of obstacle/LOS rows, or -1).
    """
    r_safe, r_obs, r_comm, gamma, u_max, range_margin, r_wall = (
        rp[0], rp[1], rp[2], rp[3], rp[4], rp[5], rp[6])
    n = x.shape[0]
    pts, sidx, start, nx = sgrid[0], sgrid[1], sgrid[2], sgrid[4][0]
    f = pts.shape[0]
    fv = np.empty((max(8 * n, 16), 5))
    iv = np.empty((fv.shape[0], 5), dtype=np.int64)
    # typed (non-literal) constants: a literal argument would compile _put once per value
    count, none = np.int64(0), np.int64(-1)
    k_safety, k_obstacle, k_wall = np.int64(SAFETY), np.int64(OBSTACLE), np.int64(WALL)
    k_range, k_los = np.int64(RANGE), np.int64(LOS)
    zero = np.float64(0.0)
    drop = prune and not keep_implied
    # robot-robot: |d|^2 - r_safe^2, d = x_i - x_j
    radius = (4 * u_max + math.sqrt(16 * (u_max * u_max) + 4 * (gamma * gamma) * (r_safe * r_safe))
              ) / (2 * gamma) if prune else np.inf
    grid = robot_grid(x, radius)
    nbuf = np.empty(n, dtype=np.int64)
    for i in range(n):
        m = neighbours(x, grid, i, radius * radius, nbuf)
        fv, iv = reserve2(fv, count + m), reserve2(iv, count + m)
        for t in range(m):
            j = nbuf[t]
            dx, dy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
            b = gamma * ((dx * dx + dy * dy) - r_safe * r_safe)
            count = _put(fv, iv, count, -2 * dx, -2 * dy, 2 * dx, 2 * dy, b,
                                  i, j, k_safety, none, none, drop, box, verts)
    # robot-sample: |x_i - x_o|^2 - r_obs^2
    if f:
        radius = (2 * u_max + math.sqrt(4 * (u_max * u_max) + 4 * (gamma * gamma) * (r_obs * r_obs))
                  ) / (2 * gamma) if prune else np.inf
        r2 = radius * radius
        for i in range(n):
            xi, yi = x[i, 0], x[i, 1]
            c0, c1, q0, q1 = sample_cells(xi, yi, radius, sgrid)
            room = count + _cells_load(c0, c1, q0, q1, nx, start)
            fv, iv = reserve2(fv, room), reserve2(iv, room)
            for cy in range(q0, q1 + 1):
                for g in range(cy * nx + c0, cy * nx + c1 + 1):
                    for t in range(start[g], start[g + 1]):
                        dx, dy = xi - pts[t, 0], yi - pts[t, 1]
                        d2 = dx * dx + dy * dy
                        if d2 <= r2:
                            count = _put(fv, iv, count, -2 * dx, -2 * dy, zero, zero,
                                                  gamma * (d2 - r_obs * r_obs), i, none,
                                                  k_obstacle, none, sidx[t], drop, box, verts)
    # walls, per robot: x - lo_x, y - lo_y, hi_x - x, hi_y - y (each minus r_wall) >= 0
    if wall:
        lo0, lo1, hi0, hi1 = rp[7] + r_wall, rp[8] + r_wall, rp[9] - r_wall, rp[10] - r_wall
        fv, iv = reserve2(fv, count + 4 * n), reserve2(iv, count + 4 * n)
        for i in range(n):
            for side in range(4):
                if side == 0:
                    c0x, c0y, h = -1.0, 0.0, x[i, 0] - lo0
                elif side == 1:
                    c0x, c0y, h = 0.0, -1.0, x[i, 1] - lo1
                elif side == 2:
                    c0x, c0y, h = 1.0, 0.0, hi0 - x[i, 0]
                else:
                    c0x, c0y, h = 0.0, 1.0, hi1 - x[i, 1]
                count = _put(fv, iv, count, c0x, c0y, zero, zero, gamma * h,
                                      i, none, k_wall, none, none, drop, box, verts)
    # range: r_comm^2 - |d|^2 for every enforced edge
    fv, iv = reserve2(fv, count + edges.shape[0]), reserve2(iv, count + edges.shape[0])
    for e in range(edges.shape[0]):
        i, j = edges[e, 0], edges[e, 1]
        dx, dy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
        b = gamma * (r_comm * r_comm - (dx * dx + dy * dy)) - range_margin
        count = _put(fv, iv, count, 2 * dx, 2 * dy, -2 * dx, -2 * dy, b,
                              i, j, k_range, np.int64(e), none, drop, box, verts)
    # LOS: s^T Q s - 1 for the samples within each edge's search radius
    if los and f and edges.shape[0]:
        radius_e = np.empty(edges.shape[0])
        r_max = 0.0
        for e in range(edges.shape[0]):
            i, j = edges[e, 0], edges[e, 1]
            dx, dy = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
            radius_e[e] = _los_radius(math.sqrt(dx * dx + dy * dy), delta_e[e], u_max, gamma,
                                      margin_e[e], exact) if prune else np.inf
            if radius_e[e] < np.inf:
                r_max = max(r_max, radius_e[e])
        rmax2 = r_max * r_max
        for e in range(edges.shape[0]):
            i, j = edges[e, 0], edges[e, 1]
            p0x, p0y, length, ex, ey = edge_frame(x[i, 0], x[i, 1], x[j, 0], x[j, 1])
            inv_d2 = 1.0 / (delta_e[e] * delta_e[e])
            c0, c1, q0, q1 = sample_cells(p0x, p0y, radius_e[e], sgrid)
            room = count + _cells_load(c0, c1, q0, q1, nx, start)
            fv, iv = reserve2(fv, room), reserve2(iv, room)
            for cy in range(q0, q1 + 1):
                for g in range(cy * nx + c0, cy * nx + c1 + 1):
                    for t in range(start[g], start[g + 1]):
                        sx, sy = pts[t, 0] - p0x, pts[t, 1] - p0y
                        d2 = sx * sx + sy * sy
                        if radius_e[e] < np.inf and not (d2 <= rmax2
                                                         and math.sqrt(d2) <= radius_e[e]):
                            continue
                        h, a, bb, big_l = los_value(sx, sy, length, ex, ey, inv_d2)
                        gix, giy, gjx, gjy = los_gradients(a, bb, big_l, ex, ey, inv_d2, exact)
                        count = _put(fv, iv, count, -gix, -giy, -gjx, -gjy,
                                              gamma * h - margin_e[e], i, j, k_los, np.int64(e),
                                              sidx[t], drop, box, verts)
    return _split(fv, iv, count)


@njit(**HELPER)
def _split(fv, iv, count):
    """Contiguous per-field arrays of the first ``count`` rows."""
    ci = np.empty((count, 2))
    cj = np.empty((count, 2))
    b = np.empty(count)
    i = np.empty(count, dtype=np.int64)
    j = np.empty(count, dtype=np.int64)
    kind = np.empty(count, dtype=np.int8)
    edge = np.empty(count, dtype=np.int64)
    sample = np.empty(count, dtype=np.int64)
    for r in range(count):
        ci[r, 0], ci[r, 1], cj[r, 0], cj[r, 1], b[r] = (
            fv[r, 0], fv[r, 1], fv[r, 2], fv[r, 3], fv[r, 4])
        i[r], j[r], kind[r], edge[r], sample[r] = iv[r, 0], iv[r, 1], iv[r, 2], iv[r, 3], iv[r, 4]
    return i, ci, j, cj, b, kind, edge, sample
