"""The env's per-step figures of the team, compiled: LOS graph and its connectivity,
observations and navigation waypoints, each one call per step.

Oracles (``tests/oracles.py``, the package's numpy code before these kernels):

- :func:`team_figures`: ``graph.los_edges``, ``graph.is_connected``,
  ``graph.algebraic_connectivity``, ``graph.subgroup_connectivity`` (flags and lambda_2 of the
  induced subgraphs), ``metrics.min_robot_distance`` (cKDTree, k = 2) and
  ``metrics.min_obstacle_distance`` (``Obstacles.distance``);
- :func:`observations`: ``envs.observation.build_observations`` (cKDTree k-nearest robots and
  boundary samples; ties broken by index);
- :func:`waypoints`: ``world.navigation.Roadmap.waypoints`` on a cost-to-go table;
- :func:`team_step`: the three above and the target distances in one call (what the env
  needs after every step);
- :func:`clip_saturate`: ``envs.actions.to_velocity`` (clip to the action box, scale,
  saturate to the speed limit; ``np.clip`` and ``world.limits.saturate``).

Connectivity is decided by a union-find over the edges; lambda_2 is ``numpy.linalg.eigvalsh``
of the dense Laplacian (as the oracle), exactly 0.0 for a disconnected graph.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT, READ, cell_of, point_grid, reserve2
from .geometry import clearance, contains_point, distance_one, occluded, scratch
from .pairs import neighbours, robot_grid

__all__ = ["clip_saturate", "observations", "team_figures", "team_step", "waypoints"]

_TINY = np.finfo(np.float64).tiny
# k-nearest searches switch from all pairs to a cell list above this many points
_BRUTE_MAX = 48


# ---------------------------------------------------------------------- connectivity
@njit(**READ)
def _find(parent: np.ndarray, a: int) -> int:
    while parent[a] != a:  # path halving
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(**HELPER)
def _lambda2(members: np.ndarray, local: np.ndarray, edges: np.ndarray, groups: np.ndarray,
             g: int) -> float:
    """lambda_2 of the connected graph induced on ``members`` (k,) (``local`` maps a robot to
    its index there or -1); only edges inside subgroup ``g`` count (g < 0: every edge).
    Closed forms for k <= 3, else ``eigvalsh`` of the dense Laplacian."""
    k = members.shape[0]
    if k <= 1:
        return 0.0
    if k <= 3:  # connected (the caller checks): K2 -> 2; path P3 -> 1, triangle K3 -> 3
        if k == 2:
            return 2.0
        count = 0
        for e in range(edges.shape[0]):
            i, j = edges[e, 0], edges[e, 1]
            if (g < 0 or (groups[i] == g and groups[j] == g)) and local[i] >= 0 \
                    and local[j] >= 0:
                count += 1
        return 3.0 if count == 3 else 1.0
    lap = np.zeros((k, k))
    for e in range(edges.shape[0]):
        i, j = edges[e, 0], edges[e, 1]
        if g >= 0 and (groups[i] != g or groups[j] != g):
            continue
        a, b = local[i], local[j]
        if a < 0 or b < 0:
            continue
        lap[a, b] -= 1.0
        lap[b, a] -= 1.0
        lap[a, a] += 1.0
        lap[b, b] += 1.0
    vals = np.linalg.eigvalsh(lap)
    return max(vals[1], _TINY)


@njit(**JIT)
def team_figures(x: np.ndarray, groups: np.ndarray, m: int, obs, r_comm: float,
                 with_lambda2: bool):
    """Everything the env reports about the bodies ``x`` (N, 2) in one pass:
    ``(edges (E, 2) int64 of the LOS graph (pairs within r_comm, not occluded, lexicographic),
    connected, lambda2, subgroup_connected (M,) bool, subgroup_lambda2 (M,),
    min_robot_distance (inf for N < 2), min_obstacle_distance (inf without obstacles))``.
    ``with_lambda2=False`` leaves the lambda_2 figures 0.0 (flags are always computed)."""
    n = x.shape[0]
    edges = np.empty((max(4 * n, 16), 2), dtype=np.int64)
    count = 0
    best = np.inf
    pbuf = scratch(obs)
    if n >= 2 and r_comm >= 0.0:
        grid = robot_grid(x, r_comm)
        nbuf = np.empty(n, dtype=np.int64)
        r2 = r_comm * r_comm
        for i in range(n):
            cnt = neighbours(x, grid, i, r2, nbuf)
            edges = reserve2(edges, count + cnt)
            for t in range(cnt):
                j = nbuf[t]
                dx, dy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
                best = min(best, dx * dx + dy * dy)
                if occluded(x[i, 0], x[i, 1], x[j, 0], x[j, 1], obs, pbuf):
                    continue
                edges[count, 0], edges[count, 1] = i, j
                count += 1
    edges = edges[:count].copy()
    if n >= 2 and best == np.inf:  # no pair within r_comm: the nearest pair is farther
        for i in range(n):
            for j in range(i + 1, n):
                dx, dy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
                best = min(best, dx * dx + dy * dy)
    min_robot = math.sqrt(best) if n >= 2 else np.inf
    min_obs = np.inf
    if obs[2].shape[0] > 1:
        for i in range(n):  # capped at the smallest so far: far polygons are skipped
            min_obs = min(min_obs, distance_one(x[i, 0], x[i, 1], min_obs, obs, pbuf))
    # connectivity: all edges, then only the intra-subgroup ones
    parent = np.arange(n)
    comps = n
    for e in range(count):
        a, b = _find(parent, edges[e, 0]), _find(parent, edges[e, 1])
        if a != b:
            parent[max(a, b)] = min(a, b)
            comps -= 1
    connected = comps <= 1
    lam = 0.0
    everyone = np.arange(n)
    if with_lambda2 and connected and n > 1:
        lam = _lambda2(everyone, everyone, edges, groups, -1)
    parent = np.arange(n)
    for e in range(count):
        i, j = edges[e, 0], edges[e, 1]
        if groups[i] != groups[j]:
            continue
        a, b = _find(parent, i), _find(parent, j)
        if a != b:
            parent[max(a, b)] = min(a, b)
    flags = np.zeros(m, dtype=np.bool_)
    sub_lam = np.zeros(m)
    root = np.full(m, -1)
    size = np.zeros(m, dtype=np.int64)
    for i in range(n):
        g = groups[i]
        size[g] += 1
        r = _find(parent, i)
        if root[g] < 0:
            root[g] = r
            flags[g] = True
        elif r != root[g]:
            flags[g] = False
    if with_lambda2:
        local = np.full(n, -1, dtype=np.int64)
        for g in range(m):
            if not flags[g] or size[g] <= 1:
                continue
            members = np.flatnonzero(groups == g)
            for t in range(members.shape[0]):
                local[members[t]] = t
            sub_lam[g] = _lambda2(members, local, edges, groups, g)
            for t in range(members.shape[0]):
                local[members[t]] = -1
    return edges, connected, lam, flags, sub_lam, min_robot, min_obs


# ---------------------------------------------------------------------- k nearest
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
    count = 0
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
    count = 0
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
                q = np.searchsorted(key, pair)
                row[c + 4] = 1.0 if q < key.shape[0] and key[q] == pair else 0.0
        if kp > 0:
            got = _nearest(x[i, 0], x[i, 1], kp, -1, spts, sids, sstart, smeta[0], smeta[1],
                           smeta[2], sdims[0], sdims[1], best_d, best_t)
            for t in range(got):
                c = op0 + 3 * t
                row[c] = spts[best_t[t], 0] - x[i, 0]
                row[c + 1] = spts[best_t[t], 1] - x[i, 1]
                row[c + 2] = 1.0
    return out


# ---------------------------------------------------------------------- waypoints
@njit(**READ)
def _sees(px, py, qx, qy, c, obs, buf) -> bool:
    """``Roadmap._clear``: the segment keeps distance >= c (c > 0) / is unoccluded (c = 0)."""
    if c > 0.0:
        return clearance(px, py, qx, qy, c, False, obs, buf) >= c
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


# ---------------------------------------------------------------------- one call per step
@njit(**JIT)
def team_step(bodies: np.ndarray, x: np.ndarray, targets: np.ndarray, groups: np.ndarray,
              m: int, obs, r_comm: float, tidx: np.ndarray, nodes: np.ndarray,
              ctg: np.ndarray, clear: float, sgrid, k: int, ko: int):
    """Everything the env reads after a step, in one call: ``(*team_figures(bodies),
    waypoints (N, 2), observations (N, dim) float32, target distances (N,))`` for bodies,
    controlled points ``x`` and their targets (see :func:`team_figures`, :func:`waypoints`,
    :func:`observations`; distances as ``np.linalg.norm(x - targets, axis=1)``)."""
    edges, connected, lam, flags, sub_lam, min_robot, min_obs = team_figures(
        bodies, groups, m, obs, r_comm, True)
    wp = waypoints(x, targets, tidx, nodes, ctg, obs, clear)
    out = observations(x, groups, m, targets, wp, edges, sgrid, k, ko)
    dist = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        dx, dy = x[i, 0] - targets[i, 0], x[i, 1] - targets[i, 1]
        dist[i] = math.sqrt(dx * dx + dy * dy)
    return edges, connected, lam, flags, sub_lam, min_robot, min_obs, wp, out, dist


# ---------------------------------------------------------------------- actions
@njit(**JIT)
def clip_saturate(a: np.ndarray, bound: float, scale: float, u_max: float) -> np.ndarray:
    """Velocity (N, 2) of the actions ``a`` (N, 2): each component clipped to
    [-bound, bound], times ``scale``, then the row scaled down to norm <= ``u_max``."""
    n = a.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        c0 = min(max(a[i, 0], -bound), bound) * scale
        c1 = min(max(a[i, 1], -bound), bound) * scale
        f = min(1.0, u_max / max(math.sqrt(c0 * c0 + c1 * c1), 1e-300))
        out[i, 0], out[i, 1] = c0 * f, c1 * f
    return out
