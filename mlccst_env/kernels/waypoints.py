"""The navigation kernel, compiled: each robot's next waypoint on the visibility roadmap.

Oracle (``tests/oracles.py``: :func:`roadmap_waypoints`, the numpy version of
``world.navigation.Roadmap.waypoints``) on a cost-to-go table. The table itself is
:func:`cost_to_go` (oracle: the numpy form ``Roadmap.cost_to_go`` had, in
``tests/test_navigation.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT, READ
from ._primitives import seg_seg_dist
from .geometry import contains_point, edge_in_box, occluded, polys_in_box, scratch

__all__ = ["cost_to_go", "new_target_waypoints", "waypoints", "waypoints_hinted"]


@njit(**READ)
def _blocks(e, px, py, qx, qy, c, lo0, lo1, hi0, hi1, obs) -> bool:
    """Edge e is one :func:`_keeps_clear`'s scan finds closer than c to the segment: its
    polygon's box and its own box meet the segment's box grown by c (the scan's prefilters),
    and its distance is < c."""
    es, ee, off, plo, phi = obs[0], obs[1], obs[2], obs[3], obs[4]
    k = np.searchsorted(off, e, side="right") - 1  # the polygon that owns edge e
    if not (lo0 <= phi[k, 0] and hi0 >= plo[k, 0] and lo1 <= phi[k, 1] and hi1 >= plo[k, 1]):
        return False
    return edge_in_box(es, ee, e, lo0, lo1, hi0, hi1) and seg_seg_dist(
        px, py, qx, qy, es[e, 0], es[e, 1], ee[e, 0], ee[e, 1]) < c


@njit(**READ)
def _keeps_clear(px, py, qx, qy, c, obs, buf, hint) -> int:
    """``clearance(p, q, cap=c) >= c`` for c > 0 and p outside every polygon: -1 when it
    holds, else the index of an edge closer than c. It decides at the first near edge
    closer than c (the least distance is >= c only if every one is, and then no near edge
    meets the segment - its distance would be 0 - so ``clearance``'s occlusion test reduces
    to p being inside a polygon, which it is not), trying first the edge ``hint`` (>= 0: the
    one that blocked this pair the step before; any edge gives the same answer)."""
    es, ee, off = obs[0], obs[1], obs[2]
    if off.shape[0] <= 1:
        return -1
    lo0, hi0 = min(px, qx) - c, max(px, qx) + c
    lo1, hi1 = min(py, qy) - c, max(py, qy) + c
    if 0 <= hint < es.shape[0] and _blocks(hint, px, py, qx, qy, c, lo0, lo1, hi0, hi1, obs):
        return hint
    for t in range(polys_in_box(lo0, lo1, hi0, hi1, obs, buf)):
        k = buf[t]
        for e in range(off[k], off[k + 1]):
            if edge_in_box(es, ee, e, lo0, lo1, hi0, hi1) and seg_seg_dist(
                    px, py, qx, qy, es[e, 0], es[e, 1], ee[e, 0], ee[e, 1]) < c:
                return e
    return -1


@njit(**READ)
def _sees(px, py, qx, qy, c, obs, buf, hints, i, col) -> bool:
    """``Roadmap._clear``: the segment keeps distance >= c (c > 0; p outside every polygon,
    as every caller here checks first) / is unoccluded (c = 0). With c > 0 and ``hints``
    (N, V + 1) not empty, ``hints[i, col]`` is the edge to try first and keeps the one that
    blocked it."""
    if c > 0.0:
        if hints.shape[0] == 0:
            return _keeps_clear(px, py, qx, qy, c, obs, buf, np.int64(-1)) < 0
        e = _keeps_clear(px, py, qx, qy, c, obs, buf, hints[i, col])
        if e >= 0:
            hints[i, col] = e
        return e < 0
    return not occluded(px, py, qx, qy, obs, buf)


@njit(**READ)
def _first_seen(px, py, reach, nodes, c, obs, buf, tested, hints, i) -> int:
    """The node of least ``reach`` (ties: lowest index) that (px, py) sees (:func:`_sees`
    with clearance c), or -1: nodes are tested in order of reach, so usually one or two
    clearance tests decide."""
    v_count = reach.shape[0]
    for v in range(v_count):
        tested[v] = False
    for _ in range(v_count):
        best, bv = np.inf, np.int64(-1)  # typed: a literal -1 compiled _sees twice
        for v in range(v_count):
            if not tested[v] and reach[v] < best:
                best, bv = reach[v], v
        if bv < 0:  # only unreachable (inf) nodes left
            return -1
        if _sees(px, py, nodes[bv, 0], nodes[bv, 1], c, obs, buf, hints, i, bv):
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
    return waypoints_hinted(x, targets, tidx, nodes, ctg, obs, c,
                            np.zeros((0, 0), dtype=np.int64))


@njit(**HELPER)
def waypoints_hinted(x, targets, tidx, nodes, ctg, obs, c, hints):
    """:func:`waypoints`, with ``hints`` (N, >= V + 1) int64 (or (0, 0): none): per robot
    the edge that blocked its segment to each node (column v) and to its target (the last
    column) at the last call, tried first and updated (the same answers; a caller keeps
    them from step to step: robots move little, so a blocked segment usually stays blocked
    by the same edge)."""
    n = x.shape[0]
    out = targets.copy()
    if obs[2].shape[0] <= 1 or nodes.shape[0] == 0:
        return out
    buf = scratch(obs)
    v_count = nodes.shape[0]
    reach = np.empty(v_count)
    tested = np.empty(v_count, dtype=np.bool_)
    last = hints.shape[1] - 1
    for i in range(n):
        px, py = x[i, 0], x[i, 1]
        inside = contains_point(px, py, obs, buf)
        if not inside and _sees(px, py, targets[i, 0], targets[i, 1], c, obs, buf, hints, i,
                                last):
            continue
        for v in range(v_count):
            dx, dy = px - nodes[v, 0], py - nodes[v, 1]
            reach[v] = math.sqrt(dx * dx + dy * dy) + ctg[v, tidx[i]]
        bv = -1
        if not inside:
            bv = _first_seen(px, py, reach, nodes, c, obs, buf, tested, hints, i)
        if bv < 0:  # pressed against (or inside) an obstacle: any unoccluded node
            bv = _first_seen(px, py, reach, nodes, 0.0, obs, buf, tested, hints, i)
        if bv >= 0:
            out[i, 0], out[i, 1] = nodes[bv, 0], nodes[bv, 1]
    return out


@njit(**JIT)
def cost_to_go(nodes: np.ndarray, targets: np.ndarray, dist: np.ndarray, obs,
               clear: float, polygons: bool) -> np.ndarray:
    """Path length (V, T) from every roadmap node (V, 2) to every target (T, 2): ``min_w
    dist[v, w] + |w - t|`` over the nodes w that see t (``dist`` (V, V) the node-to-node
    shortest paths; inf where none does). w sees t when ``polygons`` is False, else when w
    lies outside every polygon and the segment keeps clearance ``>= clear`` (``clear`` > 0;
    0: the segment is not occluded), as ``Roadmap._sees``."""
    v, t = nodes.shape[0], targets.shape[0]
    buf = scratch(obs)
    last = np.full((v, t), np.inf)
    for w in range(v):
        px, py = nodes[w, 0], nodes[w, 1]
        inside = polygons and contains_point(px, py, obs, buf)
        for k in range(t):
            qx, qy = targets[k, 0], targets[k, 1]
            if polygons:
                if inside:
                    continue
                if clear > 0.0:  # clearance(...) >= clear, decided at the first near edge
                    if _keeps_clear(px, py, qx, qy, clear, obs, buf, np.int64(-1)) >= 0:
                        continue
                elif occluded(px, py, qx, qy, obs, buf):
                    continue
            dx, dy = px - qx, py - qy
            last[w, k] = math.sqrt(dx * dx + dy * dy)
    cost = np.full((v, t), np.inf)
    for a in range(v):
        for k in range(t):
            best = np.inf
            for w in range(v):
                c = dist[a, w] + last[w, k]
                if c < best:
                    best = c
            cost[a, k] = best
    return cost


@njit(**HELPER)
def new_target_waypoints_of(x, targets, nodes, dist, obs, clear, hints) -> np.ndarray:
    """:func:`waypoints` of robots ``x`` (N, 2) toward ``targets`` (N, 2) that have no
    cost-to-go table (new targets, e.g. an escape's chain, which moves every step), computing
    the columns of only the robots that need one: a robot outside every obstacle that sees
    its target with the clearance heads straight for it and never reads its column
    (:func:`waypoints_hinted`), and each column is a function of its target alone, so the
    waypoints of ``Roadmap.waypoints(x, targets)``. ``dist`` (V, V): the roadmap's node to
    node paths; ``hints`` (N, V + 1) the caller's waypoint hints (any values give the same
    answers; updated)."""
    n = x.shape[0]
    last = np.int64(hints.shape[1] - 1)
    if obs[2].shape[0] <= 1 or nodes.shape[0] == 0:
        return targets.copy()
    buf = scratch(obs)
    tidx = np.zeros(n, dtype=np.int64)  # a needing robot's column; the others' is not read
    sub = np.empty((n, 2))
    k = 0
    for i in range(n):
        px, py = x[i, 0], x[i, 1]
        if contains_point(px, py, obs, buf) or not _sees(
                px, py, targets[i, 0], targets[i, 1], clear, obs, buf, hints, np.int64(i), last):
            tidx[i] = k
            sub[k, 0], sub[k, 1] = targets[i, 0], targets[i, 1]
            k += 1
    if k == 0:
        return targets.copy()
    ctg = cost_to_go(nodes, np.ascontiguousarray(sub[:k]), dist, obs, clear,
                     obs[2].shape[0] > 1)  # True here: a bool, as the roadmap passes it
    return waypoints_hinted(x, targets, tidx, nodes, ctg, obs, clear, hints)


@njit(**JIT)
def new_target_waypoints(x, targets, nodes, dist, obs, clear, hints) -> np.ndarray:
    """:func:`new_target_waypoints_of`, callable from Python (``Roadmap.new_target_waypoints``:
    the escape controller's chains)."""
    return new_target_waypoints_of(x, targets, nodes, dist, obs, clear, hints)
