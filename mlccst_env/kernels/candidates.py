"""Candidate edges of the filter's graph stage, fused: range search, exact occlusion, clearance
and the per-edge ellipsoid thickness in one pass.

Oracles: ``MLCCSTFilter._candidates`` (``graph.range_edges`` + ``Obstacles.segments_occluded``)
and ``MLCCSTFilter._thickness``:

- delta_ij = clip(fraction * clearance_ij, delta_floor, delta), clearance capped at ``cap``
  (``delta / fraction`` in the filter: larger clearances give delta anyway);
- an edge clamped at delta_floor (fraction * clearance < delta_floor) is *penalised* when a
  boundary sample lies strictly inside its ellipsoid (h_los < 0). Samples are searched within
  ``reach = max(L/2, delta_ij)`` of the midpoint, with the oracle's two tests (squared
  distance <= max reach^2 over clamped edges, distance <= the edge's reach).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT, reserve, reserve2
from ._primitives import edge_frame, los_value
from .geometry import clearance, contains_point, occluded, scratch
from .pairs import neighbours, robot_grid, sample_cells

__all__ = ["candidate_edges", "candidate_graph", "edge_thickness"]


@njit(**HELPER)
def _range_pairs(x, r_comm, obs, los, cap, with_clearance):
    """Pairs within r_comm (lexicographic), dropping occluded ones when ``los``; with
    ``with_clearance`` also each kept pair's clearance capped at ``cap`` (clear=True)."""
    n = x.shape[0]
    edges = np.empty((max(4 * n, 16), 2), dtype=np.int64)
    clr = np.empty(edges.shape[0])
    count = 0
    if n < 2 or not r_comm >= 0.0:
        return edges[:0].copy(), clr[:0].copy()
    grid = robot_grid(x, r_comm)
    nbuf = np.empty(n, dtype=np.int64)
    pbuf = scratch(obs)
    r2 = r_comm * r_comm
    for i in range(n):
        m = neighbours(x, grid, i, r2, nbuf)
        edges = reserve2(edges, count + m)
        clr = reserve(clr, count + m)
        for t in range(m):
            j = nbuf[t]
            c = cap
            if with_clearance:
                c = clearance(x[i, 0], x[i, 1], x[j, 0], x[j, 1], cap, with_clearance, obs,
                              pbuf)
            # a clearance > 0 means no near edge meets the segment (its distance would be
            # 0): of occluded's tests only p's containment is left
            if los and (contains_point(x[i, 0], x[i, 1], obs, pbuf)
                        if with_clearance and c > 0.0
                        else occluded(x[i, 0], x[i, 1], x[j, 0], x[j, 1], obs, pbuf)):
                continue
            edges[count, 0] = i
            edges[count, 1] = j
            if with_clearance:
                clr[count] = c
            count += 1
    return edges[:count].copy(), clr[:count].copy()


@njit(**JIT)
def candidate_edges(x: np.ndarray, r_comm: float, obs, los: bool) -> np.ndarray:
    """Edges (P, 2) int64: pairs i < j within ``r_comm`` (lexicographic order), without the
    occluded ones when ``los``. Oracle: ``graph.range_edges`` / ``graph.los_edges``."""
    return _range_pairs(x, r_comm, obs, los, np.inf, np.bool_(False))[0]


@njit(**HELPER)
def _thickness(x, edges, clr, sgrid, fraction, delta_floor, delta):
    """delta (E,), penalised (E,) from the clearances ``clr`` (E,); ``_thickness`` minus the
    clearance call."""
    e_count = edges.shape[0]
    delta_e = np.empty(e_count)
    penalised = np.zeros(e_count, dtype=np.bool_)
    pts, start, nx = sgrid[0], sgrid[2], sgrid[4][0]
    if pts.shape[0] == 0:
        for e in range(e_count):
            delta_e[e] = delta
        return delta_e, penalised
    reach_max = -np.inf
    for e in range(e_count):
        thin = fraction * clr[e]
        delta_e[e] = min(max(thin, delta_floor), delta)
        if thin < delta_floor:
            i, j = edges[e, 0], edges[e, 1]
            dx, dy = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
            reach_max = max(reach_max, max(0.5 * math.sqrt(dx * dx + dy * dy), delta_e[e]))
    if reach_max == -np.inf:
        return delta_e, penalised
    rmax2 = reach_max * reach_max
    for e in range(e_count):
        if not fraction * clr[e] < delta_floor:
            continue
        i, j = edges[e, 0], edges[e, 1]
        p0x, p0y, length, ex, ey = edge_frame(x[i, 0], x[i, 1], x[j, 0], x[j, 1])
        dx, dy = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
        reach = max(0.5 * math.sqrt(dx * dx + dy * dy), delta_e[e])
        inv_d2 = 1.0 / (delta_e[e] * delta_e[e])
        c0, c1, r0, r1 = sample_cells(p0x, p0y, reach, sgrid)
        for cy in range(r0, r1 + 1):
            for g in range(cy * nx + c0, cy * nx + c1 + 1):
                for t in range(start[g], start[g + 1]):
                    sx, sy = pts[t, 0] - p0x, pts[t, 1] - p0y
                    d2 = sx * sx + sy * sy
                    if d2 <= rmax2 and math.sqrt(d2) <= reach:
                        if los_value(sx, sy, length, ex, ey, inv_d2)[0] < 0.0:
                            penalised[e] = True
                            break
                if penalised[e]:
                    break
            if penalised[e]:
                break
    return delta_e, penalised


@njit(**JIT)
def edge_thickness(x: np.ndarray, edges: np.ndarray, obs, sgrid, cap: float, fraction: float,
                   delta_floor: float, delta: float, clear: bool = True):
    """Per-edge ``(clearance (E,), delta (E,), penalised (E,))`` for given edges (E, 2) int64
    (e.g. a kept ``fixed`` tree). Oracle: ``MLCCSTFilter._thickness`` (``clear`` is its
    ``uses_los``); clearance is capped at ``cap``."""
    buf = scratch(obs)
    clr = np.empty(edges.shape[0])
    for e in range(edges.shape[0]):
        i, j = edges[e, 0], edges[e, 1]
        clr[e] = clearance(x[i, 0], x[i, 1], x[j, 0], x[j, 1], cap, clear, obs, buf)
    delta_e, penalised = _thickness(x, edges, clr, sgrid, fraction, delta_floor, delta)
    return clr, delta_e, penalised


@njit(**JIT)
def candidate_graph(x: np.ndarray, r_comm: float, obs, sgrid, los: bool, cap: float,
                    fraction: float, delta_floor: float, delta: float):
    """The whole graph stage: ``(edges (P, 2) int64, delta (P,), penalised (P,) bool,
    clearance (P,))``.

    ``los=False`` (``mccst``): every pair within r_comm, delta = ``delta``, nothing penalised,
    clearance = ``cap`` (not computed). ``los=True``: the occlusion-free pairs with the
    thickness of :func:`edge_thickness`. Oracle: ``MLCCSTFilter._candidates``.
    """
    with_clr = los and sgrid[0].shape[0] > 0
    edges, clr = _range_pairs(x, r_comm, obs, los, cap, with_clr)
    if not with_clr:
        for e in range(edges.shape[0]):
            clr[e] = cap
        delta_e = np.empty(edges.shape[0])
        for e in range(edges.shape[0]):
            delta_e[e] = delta
        return edges, delta_e, np.zeros(edges.shape[0], dtype=np.bool_), clr
    delta_e, penalised = _thickness(x, edges, clr, sgrid, fraction, delta_floor, delta)
    return edges, delta_e, penalised, clr
