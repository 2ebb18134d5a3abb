"""The navigation kernel, compiled: each robot's next waypoint on the visibility roadmap.

Oracle (``tests/oracles.py``: :func:`roadmap_waypoints`, the numpy version of
``world.navigation.Roadmap.waypoints``) on a cost-to-go table.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import JIT, READ
from ._primitives import seg_seg_dist
from .geometry import contains_point, occluded, polys_in_box, scratch

__all__ = ["waypoints"]


@njit(**READ)
def _keeps_clear(px, py, qx, qy, c, obs, buf) -> bool:
    """``clearance(p, q, cap=c) >= c`` for c > 0 and p outside every polygon, deciding at
    the first near edge closer than c: the least distance is >= c only if every one is,
    and then no near edge meets the segment (its distance would be 0), so ``clearance``'s
    occlusion test reduces to p being inside a polygon, which it is not."""
    es, ee, off = obs[0], obs[1], obs[2]
    if off.shape[0] <= 1:
        return True
    lo0, hi0 = min(px, qx) - c, max(px, qx) + c
    lo1, hi1 = min(py, qy) - c, max(py, qy) + c
    for t in range(polys_in_box(lo0, lo1, hi0, hi1, obs, buf)):
        k = buf[t]
        for e in range(off[k], off[k + 1]):
            ax, ay, bx, by = es[e, 0], es[e, 1], ee[e, 0], ee[e, 1]
            if (lo0 <= max(ax, bx) and hi0 >= min(ax, bx)
                    and lo1 <= max(ay, by) and hi1 >= min(ay, by)
                    and seg_seg_dist(px, py, qx, qy, ax, ay, bx, by) < c):
                return False
    return True


@njit(**READ)
def _sees(px, py, qx, qy, c, obs, buf) -> bool:
    """``Roadmap._clear``: the segment keeps distance >= c (c > 0; p outside every polygon,
    as every caller here checks first) / is unoccluded (c = 0)."""
    if c > 0.0:
        return _keeps_clear(px, py, qx, qy, c, obs, buf)
    return not occluded(px, py, qx, qy, obs, buf)


@njit(**READ)
def _first_seen(px, py, reach, nodes, c, obs, buf, tested) -> int:
    """The node of least ``reach`` (ties: lowest index) that (px, py) sees (:func:`_sees`
    with clearance c), or -1: nodes are tested in order of reach, so usually one or two
    clearance tests decide."""
    v_count = reach.shape[0]
    for v in range(v_count):
        tested[v] = False
    for _ in range(v_count):
        best, bv = np.inf, -1
        for v in range(v_count):
            if not tested[v] and reach[v] < best:
                best, bv = reach[v], v
        if bv < 0:  # only unreachable (inf) nodes left
            return -1
        if _sees(px, py, nodes[bv, 0], nodes[bv, 1], c, obs, buf):
            return bv
        tested[bv] = True
    return -1


@njit(**JIT)
def waypoints(x: np.ndarray, targets: np.ndarray, tidx: np.ndarray, nodes: np.ndarray,
              ctg: np.ndarray, obs, c: float) -> np.ndarray:
    """Next waypoint (N, 2) of robots ``x`` toward ``targets`` (N, 2): the target when the
    straight segment keeps clearance ``c`` (and the robot is outside every obstacle), else
    the roadmap node v minimising ``|x - v| + ctg[v, tidx]`` among those it sees with
    clearance c (failing that, among the unoccluded ones; failing that, the target).
    ``ctg`` (V, T): cost-to-go of each node to each distinct target, ``tidx`` (N,) int64 the
    column of each robot's target."""
    n = x.shape[0]
    out = targets.copy()
    if obs[2].shape[0] <= 1 or nodes.shape[0] == 0:
        return out
    buf = scratch(obs)
    v_count = nodes.shape[0]
    reach = np.empty(v_count)
    tested = np.empty(v_count, dtype=np.bool_)
    for i in range(n):
        px, py = x[i, 0], x[i, 1]
        inside = contains_point(px, py, obs, buf)
        if not inside and _sees(px, py, targets[i, 0], targets[i, 1], c, obs, buf):
            continue
        for v in range(v_count):
            dx, dy = px - nodes[v, 0], py - nodes[v, 1]
            reach[v] = math.sqrt(dx * dx + dy * dy) + ctg[v, tidx[i]]
        bv = -1
        if not inside:
            bv = _first_seen(px, py, reach, nodes, c, obs, buf, tested)
        if bv < 0:  # pressed against (or inside) an obstacle: any unoccluded node
            bv = _first_seen(px, py, reach, nodes, 0.0, obs, buf, tested)
        if bv >= 0:
            out[i, 0], out[i, 1] = nodes[bv, 0], nodes[bv, 1]
    return out
