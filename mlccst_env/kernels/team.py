"""The env's per-step figures of the team, compiled: LOS graph and its connectivity, and
everything the env reads after a step in one call.

Oracles (``tests/oracles.py``, the package's numpy code before these kernels):

- :func:`team_figures`: :func:`oracles.team_figures` (``graph.los_edges``,
  ``graph.is_connected``, ``graph.algebraic_connectivity``, ``graph.subgroup_connectivity``:
  flags and lambda_2 of the induced subgraphs; cKDTree k = 2 for the robot distance,
  ``Obstacles.distance`` for the obstacle distance);
- :func:`team_step`: :func:`team_figures`, :func:`~.waypoints.waypoints` and
  :func:`~.nearest.observations` and the target distances in one call (what the env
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

from ._grid import HELPER, JIT, READ, reserve2
from .geometry import boundary_distance, contains_point, crosses, scratch
from .nearest import observations
from .pairs import neighbours, robot_grid
from .waypoints import waypoints_hinted

__all__ = ["clip_saturate", "graph_lambdas", "kept_lambdas", "lambda_cache", "team_figures",
           "team_step"]

_TINY = np.finfo(np.float64).tiny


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
    inside = np.zeros(n, dtype=np.bool_)  # each body's containment, once (occluded's last test)
    if obs[2].shape[0] > 1:
        for i in range(n):
            inside[i] = contains_point(x[i, 0], x[i, 1], obs, pbuf)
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
                if inside[i] or crosses(x[i, 0], x[i, 1], x[j, 0], x[j, 1], obs, pbuf):
                    continue  # = occluded(x_i, x_j)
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
            min_obs = min(min_obs, 0.0 if inside[i]  # = distance_one(x_i, cap=min_obs)
                          else boundary_distance(x[i, 0], x[i, 1], min_obs, obs, pbuf))
    # connectivity: all edges, then only the intra-subgroup ones
    parent = np.arange(n)
    comps = n
    for e in range(count):
        a, b = _find(parent, edges[e, 0]), _find(parent, edges[e, 1])
        if a != b:
            parent[max(a, b)] = min(a, b)
            comps -= 1
    connected = comps <= 1
    parent = np.arange(n)
    for e in range(count):
        i, j = edges[e, 0], edges[e, 1]
        if groups[i] != groups[j]:
            continue
        a, b = _find(parent, i), _find(parent, j)
        if a != b:
            parent[max(a, b)] = min(a, b)
    flags = np.zeros(m, dtype=np.bool_)
    root = np.full(m, -1)
    for i in range(n):
        g = groups[i]
        r = _find(parent, i)
        if root[g] < 0:
            root[g] = r
            flags[g] = True
        elif r != root[g]:
            flags[g] = False
    lam, sub_lam = 0.0, np.zeros(m)
    if with_lambda2:
        lam, sub_lam = graph_lambdas(n, edges, connected, flags, groups, m)
    return edges, connected, lam, flags, sub_lam, min_robot, min_obs


@njit(**HELPER)
def graph_lambdas(n: int, edges: np.ndarray, connected: bool, flags: np.ndarray,
                  groups: np.ndarray, m: int):
    """``(lambda2, subgroup_lambda2 (M,))`` of :func:`team_figures` from its graph: the
    team's (0.0 unless ``connected``) and each connected subgroup's (``flags``); a function
    of the edges alone (with n and the groups), so a caller may keep it while they stay."""
    return _some_lambdas(n, edges, connected, flags, groups, m, np.ones(m + 1, dtype=np.bool_))


@njit(**HELPER)
def _some_lambdas(n, edges, connected, flags, groups, m, want):
    """:func:`graph_lambdas` of the figures ``want`` (M + 1,) asks for (the team's first,
    then each subgroup's); the others 0.0. A subgroup's figure is a function of the edges
    inside it alone."""
    lam = 0.0
    everyone = np.arange(n)
    if want[0] and connected and n > 1:
        lam = _lambda2(everyone, everyone, edges, groups, np.int64(-1))
    sub_lam = np.zeros(m)
    size = np.zeros(m, dtype=np.int64)
    for i in range(n):
        size[groups[i]] += 1
    local = np.full(n, -1, dtype=np.int64)
    for g in range(m):
        if not want[1 + g] or not flags[g] or size[g] <= 1:
            continue
        members = np.empty(size[g], dtype=np.int64)  # = np.flatnonzero(groups == g)
        t = 0
        for i in range(n):
            if groups[i] == g:
                members[t] = i
                t += 1
        for t in range(members.shape[0]):
            local[members[t]] = t
        sub_lam[g] = _lambda2(members, local, edges, groups, g)
        for t in range(members.shape[0]):
            local[members[t]] = -1
    return lam, sub_lam


def lambda_cache(b: int, n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An empty cache of the lambda_2 figures of B graphs of n robots in m subgroups (for
    :func:`kept_lambdas`): each row's edges (B, C, 2) int64, their count (B,) int64 (-1:
    nothing kept), the team's and each subgroup's lambda_2 (B, 1 + m)."""
    cap = n * (n - 1) // 2 if n <= 64 else 8 * n  # a larger graph is recomputed each time
    return (np.zeros((b, cap, 2), dtype=np.int64), np.full(b, -1, dtype=np.int64),
            np.zeros((b, 1 + m)))


@njit(**READ)
def _inside(edges, e: int, groups, g: int) -> bool:
    """Edge e joins two robots of subgroup g (any edge for g < 0)."""
    return g < 0 or (groups[edges[e, 0]] == g and groups[edges[e, 1]] == g)


@njit(**HELPER)
def _same_edges(edges, kept, count: int, groups, g: int) -> bool:
    """The edges inside subgroup g (every edge for g < 0) are the same, in the same order, in
    ``edges`` and in the first ``count`` rows of ``kept``."""
    i, j, e_count = np.int64(0), np.int64(0), edges.shape[0]  # int64: one signature of _inside
    while True:
        while i < e_count and not _inside(edges, i, groups, g):
            i += 1
        while j < count and not _inside(kept, j, groups, g):
            j += 1
        if i == e_count or j == count:
            return i == e_count and j == count
        if edges[i, 0] != kept[j, 0] or edges[i, 1] != kept[j, 1]:
            return False
        i += 1
        j += 1


@njit(**HELPER)
def kept_lambdas(b, n, edges, connected, flags, groups, m, lam_edges, lam_count, lam_vals):
    """:func:`graph_lambdas` of graph b, reusing those kept with its last graph: the team's
    when all the edges are the same, a subgroup's when the edges inside it are (most steps:
    the lambda_2 figures are functions of the edges, with n and the groups, which a cache row
    keeps); the figures and the graph are kept for the next call when they fit."""
    count = lam_count[b]
    want = np.ones(m + 1, dtype=np.bool_)
    if count >= 0:
        kept = lam_edges[b]
        want[0] = not _same_edges(edges, kept, count, groups, np.int64(-1))
        for g in range(m):
            want[1 + g] = want[0] and not _same_edges(edges, kept, count, groups, g)
    lam, sub = _some_lambdas(n, edges, connected, flags, groups, m, want)
    if not want[0]:
        lam = lam_vals[b, 0]
    for g in range(m):
        if not want[1 + g]:
            sub[g] = lam_vals[b, 1 + g]
    e_count = edges.shape[0]
    lam_count[b] = -1
    if e_count <= lam_edges.shape[1]:
        for e in range(e_count):
            lam_edges[b, e, 0], lam_edges[b, e, 1] = edges[e, 0], edges[e, 1]
        lam_vals[b, 0] = lam
        for g in range(m):
            lam_vals[b, 1 + g] = sub[g]
        lam_count[b] = e_count
    return lam, sub


# ---------------------------------------------------------------------- one call per step
@njit(**JIT)
def team_step(bodies: np.ndarray, x: np.ndarray, targets: np.ndarray, groups: np.ndarray,
              m: int, obs, r_comm: float, tidx: np.ndarray, nodes: np.ndarray,
              ctg: np.ndarray, clear: float, sgrid, k: int, ko: int, with_lambda2: bool,
              hints: np.ndarray, lam_edges: np.ndarray, lam_count: np.ndarray,
              lam_vals: np.ndarray, b: int):
    """Everything the env reads after a step, in one call: ``(*team_figures(bodies),
    waypoints (N, 2), observations (N, dim) float32, target distances (N,))`` for bodies,
    controlled points ``x`` and their targets (see :func:`team_figures`, :func:`waypoints`,
    :func:`observations`; distances as ``np.linalg.norm(x - targets, axis=1)``);
    ``with_lambda2=False`` leaves the lambda_2 figures 0.0 (nothing else reads them), else
    they are :func:`kept_lambdas` of row ``b`` of the cache ``lam_edges, lam_count,
    lam_vals`` (:func:`lambda_cache`); ``hints`` the caller's waypoint hints
    (:func:`~.waypoints.waypoints_hinted`, updated; (0, 0): none)."""
    edges, connected, lam, flags, sub_lam, min_robot, min_obs = team_figures(
        bodies, groups, m, obs, r_comm, np.bool_(False))
    if with_lambda2:
        lam, sub_lam = kept_lambdas(b, x.shape[0], edges, connected, flags, groups, m,
                                    lam_edges, lam_count, lam_vals)
    wp = waypoints_hinted(x, targets, tidx, nodes, ctg, obs, clear, hints)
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
