"""Polygon queries: occlusion, clearance, containment and distance, one compiled pass each.

All kernels take the packed obstacle tuple ``obs`` of :func:`prepare_obstacles` (built once
per obstacle set). They mirror ``mlccst_env.geometry.Obstacles`` exactly, prefilters
included: a polygon is looked at only when its bounding box overlaps the query box (the
oracle's ``_pairs_by_box``), and segment queries look only at edges whose own box overlaps
(``near_edges``). The polygon cell list (:func:`._grid.box_grid`) only narrows the polygons
whose boxes are compared, so it never changes a result.

The per-point / per-segment functions (``contains_point``, ``occluded``, ...) are the building
blocks of the fused kernels in ``candidates``, ``rows`` and ``verify``; ``buf`` is an int64
scratch array of length >= K (allocate once per kernel call with :func:`scratch`).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numba import njit

from ._grid import HELPER, JIT, READ, box_grid, cell_of
from ._primitives import point_seg_dist, seg_intersect, seg_seg_dist


class PolygonSet(Protocol):
    """What :func:`prepare_obstacles` reads of an obstacle set (``mlccst_env.geometry.
    Obstacles`` has it; a protocol, so the kernels do not import the module that calls
    them)."""

    @property
    def edge_start(self) -> np.ndarray: ...

    @property
    def edge_end(self) -> np.ndarray: ...

    @property
    def offsets(self) -> np.ndarray: ...

    def bounds(self) -> tuple[np.ndarray, np.ndarray]: ...

__all__ = ["OBSTACLE_FIELDS", "contains", "point_distance", "prepare_obstacles",
           "segment_clearance", "segments_occluded", "signed_distance"]

OBSTACLE_FIELDS = ("edge_start", "edge_end", "offsets", "poly_lo", "poly_hi",
                   "grid_meta", "grid_dims", "grid_start", "grid_items")


def prepare_obstacles(obstacles: PolygonSet, cell: float | None = None) -> tuple:
    """Pack an :class:`~mlccst_env.geometry.Obstacles` for the kernels (once per obstacle set).

    Returns a plain tuple (a namedtuple costs ~0.7 us more per kernel call) laid out as
    :data:`OBSTACLE_FIELDS`: ``edge_start``, ``edge_end`` (E, 2) float64, ``offsets`` (K+1,)
    int64 (polygon k owns edges ``offsets[k]:offsets[k+1]``), ``poly_lo``, ``poly_hi`` (K, 2)
    float64 (``Obstacles.bounds()``), and the polygon cell list ``grid_meta`` (3,) float64
    [ox, oy, cell], ``grid_dims`` (2,) int64 [nx, ny], ``grid_start`` (nx*ny+1,),
    ``grid_items`` int64. All arrays fresh, writable and C-contiguous. ``cell`` defaults to
    the side of a square holding one polygon on average (any value gives identical results).
    """
    # fresh writable copies: numba types read-only arrays (Obstacles' are) separately
    es = np.array(obstacles.edge_start, dtype=np.float64).reshape(-1, 2)
    ee = np.array(obstacles.edge_end, dtype=np.float64).reshape(-1, 2)
    off = np.array(obstacles.offsets, dtype=np.int64)
    lo, hi = (np.array(a, dtype=np.float64).reshape(-1, 2) for a in obstacles.bounds())
    if cell is None:
        k = len(lo)
        area = float(np.prod(hi.max(0) - lo.min(0))) if k else 0.0
        cell = math.sqrt(area / k) if area > 0 else 1.0
    meta, dims, start, items = box_grid(lo, hi, float(cell))
    return (es, ee, off, lo, hi, meta, dims, start, items)


@njit(**HELPER)
def scratch(obs) -> np.ndarray:
    """Scratch buffer (K,) int64 for :func:`polys_in_box`."""
    return np.empty(max(obs[2].shape[0] - 1, 1), dtype=np.int64)


@njit(**READ)
def polys_in_box(lo0, lo1, hi0, hi1, obs, buf) -> int:
    """Write into ``buf`` every polygon whose closed bounding box overlaps [lo, hi]; return the
    count. Each polygon is reported once: only from the cell of the overlap's lower corner."""
    plo, phi, meta, dims, start, items = obs[3], obs[4], obs[5], obs[6], obs[7], obs[8]
    ox, oy, cell = meta[0], meta[1], meta[2]
    nx, ny = dims[0], dims[1]
    c0, c1 = cell_of(lo0, ox, cell, nx), cell_of(hi0, ox, cell, nx)
    r0, r1 = cell_of(lo1, oy, cell, ny), cell_of(hi1, oy, cell, ny)
    count = 0
    for cy in range(r0, r1 + 1):
        for cx in range(c0, c1 + 1):
            g = cy * nx + cx
            for t in range(start[g], start[g + 1]):
                k = items[t]
                if not (lo0 <= phi[k, 0] and hi0 >= plo[k, 0]
                        and lo1 <= phi[k, 1] and hi1 >= plo[k, 1]):
                    continue
                if (cell_of(max(lo0, plo[k, 0]), ox, cell, nx) != cx
                        or cell_of(max(lo1, plo[k, 1]), oy, cell, ny) != cy):
                    continue
                buf[count] = k
                count += 1
    return count


@njit(**READ)
def edge_in_box(es, ee, e, lo0, lo1, hi0, hi1) -> bool:
    """Edge e's own box meets [lo, hi] (closed): the segment queries' per-edge prefilter."""
    ax, ay, bx, by = es[e, 0], es[e, 1], ee[e, 0], ee[e, 1]
    return (lo0 <= max(ax, bx) and hi0 >= min(ax, bx)
            and lo1 <= max(ay, by) and hi1 >= min(ay, by))


@njit(**READ)
def contains_point(x, y, obs, buf) -> bool:
    """``Obstacles.contains`` for one point: odd crossing number of some polygon whose box
    holds the point, or within 1e-12 of one of its edges (closed sets)."""
    es, ee, off = obs[0], obs[1], obs[2]
    for t in range(polys_in_box(x, y, x, y, obs, buf)):
        k = buf[t]
        odd = False
        for e in range(off[k], off[k + 1]):
            ax, ay, bx, by = es[e, 0], es[e, 1], ee[e, 0], ee[e, 1]
            if (ay > y) != (by > y):
                xint = ax + (y - ay) * (bx - ax) / (by - ay)
                if x < xint:
                    odd = not odd
            if point_seg_dist(x, y, ax, ay, bx, by) <= 1e-12:
                return True
        if odd:
            return True
    return False


@njit(**READ)
def boundary_distance(x, y, cap, obs, buf) -> float:
    """``Obstacles.distance_to_boundary`` for one point: min(cap, distance to every edge of
    every polygon whose box meets [x - cap, x + cap]); inf without polygons."""
    es, ee, off = obs[0], obs[1], obs[2]
    if off.shape[0] <= 1:
        return np.inf
    d = cap
    for t in range(polys_in_box(x - cap, y - cap, x + cap, y + cap, obs, buf)):
        k = buf[t]
        for e in range(off[k], off[k + 1]):
            d = min(d, point_seg_dist(x, y, es[e, 0], es[e, 1], ee[e, 0], ee[e, 1]))
    return d


@njit(**READ)
def distance_one(x, y, cap, obs, buf) -> float:
    """``Obstacles.distance`` for one point: 0 inside (or on) a polygon, else the capped
    boundary distance."""
    if contains_point(x, y, obs, buf):
        return 0.0
    return boundary_distance(x, y, cap, obs, buf)


@njit(**READ)
def occluded(px, py, qx, qy, obs, buf) -> bool:
    """``Obstacles.segments_occluded`` for one segment: it meets a near edge (boxes overlap,
    closed test) or, crossing none, its endpoint p is inside a polygon."""
    if obs[2].shape[0] <= 1:
        return False
    return crosses(px, py, qx, qy, obs, buf) or contains_point(px, py, obs, buf)


@njit(**READ)
def crosses(px, py, qx, qy, obs, buf) -> bool:
    """The segment meets a near edge (:func:`occluded` without its containment test, for
    callers that know whether p is inside)."""
    es, ee, off = obs[0], obs[1], obs[2]
    if off.shape[0] <= 1:
        return False
    lo0, hi0 = min(px, qx), max(px, qx)
    lo1, hi1 = min(py, qy), max(py, qy)
    for t in range(polys_in_box(lo0, lo1, hi0, hi1, obs, buf)):
        k = buf[t]
        for e in range(off[k], off[k + 1]):
            if edge_in_box(es, ee, e, lo0, lo1, hi0, hi1) and seg_intersect(
                    px, py, qx, qy, es[e, 0], es[e, 1], ee[e, 0], ee[e, 1]):
                return True
    return False


@njit(**READ)
def clearance(px, py, qx, qy, cap, clear, obs, buf) -> float:
    """``Obstacles.segment_clearance`` for one segment: min(cap, segment-segment distance to
    every edge whose box meets the segment's box grown by cap), 0 if occluded (unless
    ``clear`` promises it is not); ``cap`` without polygons."""
    es, ee, off = obs[0], obs[1], obs[2]
    if off.shape[0] <= 1:
        return cap
    lo0, hi0 = min(px, qx) - cap, max(px, qx) + cap
    lo1, hi1 = min(py, qy) - cap, max(py, qy) + cap
    d = cap
    for t in range(polys_in_box(lo0, lo1, hi0, hi1, obs, buf)):
        k = buf[t]
        for e in range(off[k], off[k + 1]):
            if edge_in_box(es, ee, e, lo0, lo1, hi0, hi1):
                d = min(d, seg_seg_dist(px, py, qx, qy, es[e, 0], es[e, 1], ee[e, 0], ee[e, 1]))
                if d == 0.0:  # the least a distance can be: the answer whatever is left
                    return 0.0
    if not clear and d > 0.0 and occluded(px, py, qx, qy, obs, buf):
        return 0.0
    return d


# ---------------------------------------------------------------------- array kernels
@njit(**JIT)
def segments_occluded(p: np.ndarray, q: np.ndarray, obs) -> np.ndarray:
    """Bool (S,): closed segment [p_s, q_s] meets some polygon. ``p, q`` (S, 2) float64.
    Oracle: ``Obstacles.segments_occluded``."""
    buf = scratch(obs)
    out = np.zeros(p.shape[0], dtype=np.bool_)
    for s in range(p.shape[0]):
        out[s] = occluded(p[s, 0], p[s, 1], q[s, 0], q[s, 1], obs, buf)
    return out


@njit(**JIT)
def segment_clearance(p: np.ndarray, q: np.ndarray, obs, cap: float = np.inf,
                      clear: bool = False) -> np.ndarray:
    """Distance (S,) from segment [p_s, q_s] to the polygons capped at ``cap`` (0 if occluded;
    ``clear=True`` skips that test). Oracle: ``Obstacles.segment_clearance``."""
    buf = scratch(obs)
    out = np.empty(p.shape[0])
    for s in range(p.shape[0]):
        out[s] = clearance(p[s, 0], p[s, 1], q[s, 0], q[s, 1], cap, clear, obs, buf)
    return out


@njit(**JIT)
def point_distance(x: np.ndarray, obs, cap: float = np.inf) -> np.ndarray:
    """Distance (n,) from each point of ``x`` (n, 2) to the polygons (0 inside), capped at
    ``cap``; inf without polygons. Oracle: ``Obstacles.distance``."""
    buf = scratch(obs)
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        out[i] = distance_one(x[i, 0], x[i, 1], cap, obs, buf)
    return out


@njit(**JIT)
def contains(x: np.ndarray, obs) -> np.ndarray:
    """Bool (n,): point lies in the closed union of the polygons. Oracle: ``Obstacles.contains``.
    """
    buf = scratch(obs)
    out = np.zeros(x.shape[0], dtype=np.bool_)
    for i in range(x.shape[0]):
        out[i] = contains_point(x[i, 0], x[i, 1], obs, buf)
    return out


@njit(**JIT)
def signed_distance(x: np.ndarray, obs, cap: float = np.inf) -> np.ndarray:
    """Signed distance (n,): the capped boundary distance outside, minus it inside (or on) a
    polygon; inf without polygons. Oracle:
    ``Obstacles.signed_distance``."""
    buf = scratch(obs)
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        d = boundary_distance(x[i, 0], x[i, 1], cap, obs, buf)
        out[i] = -d if contains_point(x[i, 0], x[i, 1], obs, buf) else d
    return out
