"""The nominal controllers of B env copies in one compiled call: :func:`nominal_batch`.

What each copy's ``LOSCoordinationEnv`` does in Python after a step for the controller its
actions go through (``nominal="task"``: ``agents.TaskPolicy``; ``"escape"``:
``agents.EscapePolicy``): the progress clock's tick, the plan of the new state (the escape
controller's stall history and decision, its kept slots or the chain of an escape, the
roadmap's next waypoints toward the plan's targets), the controller's command toward the plan
(:func:`~.task_law.task_law`), the distance of each robot to its success region (the holds
read it) and the ``progress_clock`` / ``scripted`` observation blocks. State lives in arrays
with a leading copy axis (``envs.batch_nominal.BatchNominal`` keeps them and writes them into
a copy's policy when something reads it).

An escape's start (new kept slots: ``world.tasks``' holdable layout, rare) stays Python: a
copy whose stall starts an escape returns with ``start[b]`` set (1: the controller's own
window, 2: a request) after its history and clock, before its plan; the caller starts the
escape in the arrays and calls again with ``stage=2`` for those copies (the plan without the
history step). Unicycles: the plan is of the controlled points, the LOS graph of the bodies
(``World.bodies``). Sub-goal actions move the plan's targets and waypoints:
:func:`nominal_commands` is the law toward the moved ones, on the LOS graph the plan kept.

One thread: a copy's plan is a few microseconds, and ``prange`` doubled the kernel's cold
compile (15 against 8 s after ``env_batch`` in one process) for no step rate a benchmark
could tell apart from the noise (the escape residual at B = 64).

Oracle: each copy's own PettingZoo env and policy, step for step (``tests/
test_batch_nominal.py``): the same kernels and numpy's operation order (the mean task
distance as numpy's pairwise sum, :func:`np_sum`), so the same bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT, READ
from .distances import _region_distances, task_distances
from .escape import chain_parents
from .map_stack import map_obstacles
from .task_law import task_law
from .team import team_figures
from .unicycle import body_offset
from .waypoints import new_target_waypoints_of, waypoints_hinted

__all__ = ["FP_FIELDS", "IP_FIELDS", "MODES", "chain_targets", "nominal_batch", "nominal_commands",
           "np_sum"]

#: the escape modes' codes (``agents.escape.ESCAPE_MODES`` in order)
MODES = ("follow", "hub_follow", "team", "hub", "scatter")
#: the integer settings ``ip`` of :func:`nominal_batch`, in order
IP_FIELDS = ("escape", "window", "trigger_window", "duration", "clock", "clock_col",
             "scripted", "scripted_col", "num_subgroups", "unicycle")
#: the float settings ``fp`` of :func:`nominal_batch`, in order (the map's own, the success
#: tolerance, ``r_comm``, the roadmap's clearance and ``u_max``, come from its ``ep`` row:
#: ``env_step.EP_FIELDS``)
FP_FIELDS = ("min_progress", "follow_far", "follow_near", "k_p", "k_c", "nominal_u_max",
             "clock_progress", "clock_steps", "clock_cap")


@njit(**READ)
def _block(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's pairwise sum of ``a[lo:lo + n]`` for n <= 128 (one block)."""
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(**HELPER)
def np_sum(a: np.ndarray) -> float:
    """``np.sum`` of a contiguous float64 vector, bit for bit (numpy's pairwise summation:
    eight accumulators in blocks of up to 128; above, the sum of the two halves, the first
    a multiple of 8 long). No recursion (a cached recursive kernel crashed on loading): the
    halves are an explicit stack of tasks, (lo, n, 0) a sum to take, (0, 0, 1) the sum of
    the last two results."""
    tasks = np.empty((192, 3), dtype=np.int64)
    vals = np.empty(64)
    tasks[0, 0], tasks[0, 1], tasks[0, 2] = 0, a.shape[0], 0
    nt, nv = 1, 0
    while nt > 0:
        nt -= 1
        lo, n, kind = tasks[nt, 0], tasks[nt, 1], tasks[nt, 2]
        if kind == 1:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        elif n <= 128:
            vals[nv] = _block(a, lo, n)
            nv += 1
        else:
            n2 = n // 2
            n2 -= n2 % 8
            tasks[nt, 0], tasks[nt, 1], tasks[nt, 2] = 0, 0, 1
            tasks[nt + 1, 0], tasks[nt + 1, 1], tasks[nt + 1, 2] = lo + n2, n - n2, 0
            tasks[nt + 2, 0], tasks[nt + 2, 1], tasks[nt + 2, 2] = lo, n2, 0
            nt += 3
    return vals[0]


@njit(**HELPER)
def _stalled(hist, count, w, min_progress, done) -> bool:
    """``EscapePolicy._stalled``: the mean task distance fell by less than ``min_progress``
    over the last ``w`` steps of the history ``hist[:count]``, and the team is not done."""
    return count > w and hist[count - 1 - w] - hist[count - 1] < min_progress and not done


@njit(**HELPER)
def _chain_targets(xb, d, g, m, chain, base, mode, hub, offsets, edges) -> np.ndarray:
    """``EscapePolicy._targets`` in an escape with a chain: the kept slots ``base`` with
    the chain's robots sent along it (``mode``: :data:`MODES`' index)."""
    n = xb.shape[0]
    out = base.copy()
    if mode == 3:  # hub
        for i in range(n):
            if chain[i]:
                out[i, 0], out[i, 1] = hub[0], hub[1]
    elif mode == 4:  # scatter
        for i in range(n):
            if chain[i]:
                out[i, 0] += offsets[i, 0]
                out[i, 1] += offsets[i, 1]
    elif mode == 2:  # team: one chain toward the robot nearest the hub
        top, best = 0, np.inf
        for i in range(n):
            dx, dy = xb[i, 0] - hub[0], xb[i, 1] - hub[1]
            r = math.sqrt(dx * dx + dy * dy)
            if r < best:
                top, best = i, r
        parent = chain_parents(edges, np.zeros(n, dtype=np.int64),
                               np.full(n, top, dtype=np.int64))
        for i in range(n):
            if chain[i] and i != top:
                out[i, 0], out[i, 1] = xb[parent[i], 0], xb[parent[i], 1]
        out[top, 0], out[top, 1] = hub[0], hub[1]
    else:  # follow, hub_follow: per subgroup toward its member nearest the region
        lead = np.full(m, -1, dtype=np.int64)
        for i in range(n):  # np.lexsort((d, g))'s first of each subgroup: least d, then index
            k = lead[g[i]]
            if k < 0 or d[i] < d[k]:
                lead[g[i]] = i
        leader = np.empty(n, dtype=np.int64)
        for i in range(n):
            leader[i] = lead[g[i]]
        parent = chain_parents(edges, g, leader)
        for i in range(n):
            if chain[i] and leader[i] != i:
                out[i, 0], out[i, 1] = xb[parent[i], 0], xb[parent[i], 1]
            elif chain[i] and mode == 1:
                out[i, 0], out[i, 1] = hub[0], hub[1]
    return out


@njit(**JIT)
def chain_targets(x, d, groups, m, chain, base, mode, hub, offsets, edges) -> np.ndarray:
    """``EscapePolicy._targets`` in an escape with a chain, callable from Python: each
    robot's kept slot ``base`` (N, 2), the chain's robots (``chain`` (N,) bool) sent along
    it by ``mode`` (the index of :data:`MODES`): to the ``hub``, by their scatter
    ``offsets``, or to their breadth-first parent toward the leader over the LOS ``edges``;
    ``d`` (N,) the task distances, ``groups`` (N,) of ``m`` subgroups."""
    return _chain_targets(x, d, groups, m, chain, base, mode, hub, offsets, edges)


@njit(**HELPER)
def _one(b, stage, x, th, groups, obs, sites, radii, rsites, rradii, rdiscs, rz, ep, nodes,
         dist, targets, wp_world, steps, hist, hlen, left, escapes, req, chain, slots,
         has_slots, sctg, offsets, hub, clock, ip, fp, modes, plan_t, plan_w, cmd, rdist,
         tdist, escaping, start, edges_out, edge_count, hints, lam_edges, lam_count,
         obs_out) -> None:
    """Copy b of :func:`nominal_batch`."""
    xb = x[b]
    n = xb.shape[0]
    d = task_distances(xb, groups, sites, radii)
    tol, r_comm, clear, u_max = ep[6], ep[9], ep[10], ep[12]
    rd = _region_distances(xb, groups, rsites, rradii, rdiscs)
    outside = 0
    for i in range(n):  # and whether every robot is inside its region
        rdist[b, i] = rd[i]
        outside += 0 if rd[i] <= tol else 1
        tdist[b, i] = d[i]
    done = outside == 0
    start[b] = 0
    if stage == 1:
        d_ave = np_sum(d) / n
        if ip[4] and d_ave <= clock[b, 0] - fp[6]:  # the progress clock's tick
            clock[b, 0], clock[b, 1] = d_ave, steps[b]
        if ip[0]:  # the stall history (a deque of window + 1) and the escape's decision
            h, w = hlen[b], ip[1]
            if h == w + 1:
                for t in range(w):
                    hist[b, t] = hist[b, t + 1]
                h -= 1
            hist[b, h] = d_ave
            hlen[b] = h + 1
            asked = req[b]
            req[b] = False
            if left[b] <= 0:
                if _stalled(hist[b], hlen[b], w, fp[0], done):
                    start[b] = 1
                    return
                if asked and _stalled(hist[b], hlen[b], ip[2], fp[0], done):
                    start[b] = 2
                    return
    base = slots[b] if has_slots[b] else targets[b]
    kind = 1 if has_slots[b] else 0  # the world's targets, the kept slots, a chain's
    out = base
    if lam_count[b] >= 0:  # the advance kept this state's LOS graph (its lambda_2 cache)
        edges = lam_edges[b, :lam_count[b]].copy()
    else:
        bodies = body_offset(xb, th[b], ep[19]) if ip[9] else xb  # World.bodies (unicycles)
        edges = team_figures(bodies, groups, ip[8], obs, r_comm, np.bool_(False))[0]
    edge_count[b] = edges.shape[0]  # the sub-goal actions' commands read them (same state)
    for e in range(min(edges.shape[0], edges_out.shape[1])):
        edges_out[b, e, 0], edges_out[b, e, 1] = edges[e, 0], edges[e, 1]
    if ip[0] and left[b] > 0:
        anyone = False
        for i in range(n):
            chain[b, i] = chain[b, i] and d[i] > fp[2]
            anyone = anyone or chain[b, i]
        if anyone:
            mode = modes[(escapes[b] - 1) % modes.shape[0]]
            out = _chain_targets(xb, d, groups, ip[8], chain[b], base, mode, hub[b],
                                 offsets[b], edges)
            kind = 2
    escaping[b] = left[b] > 0
    if left[b] > 0:
        left[b] -= 1
        if left[b] == 0:
            hlen[b] = 0
    v = nodes.shape[0]
    hb = hints[b]  # the copy's waypoint hints (any values: the same waypoints)
    if kind == 0:
        wp = wp_world[b].copy()
    elif kind == 1:
        wp = waypoints_hinted(xb, out, np.arange(n), nodes, sctg[b, :v], obs, clear, hb)
    else:
        wp = new_target_waypoints_of(xb, out, nodes, np.ascontiguousarray(dist[b, :v, :v]),
                                     obs, clear, hb)
    u = task_law(xb, out, wp, groups, rz, edges, fp[3], fp[4], fp[5])
    for i in range(n):
        for c in range(2):
            plan_t[b, i, c] = out[i, c]
            plan_w[b, i, c] = wp[i, c]
            cmd[b, i, c] = u[i, c]
    if ip[4]:  # the progress clock block: steps since progress, the escape flag
        tick = np.float32(min((steps[b] - clock[b, 1]) / fp[7], fp[8]))
        flag = np.float32(1.0 if escaping[b] else 0.0)
        for i in range(n):
            obs_out[b, i, ip[5]] = tick
            obs_out[b, i, ip[5] + 1] = flag
    if ip[6]:  # the scripted block: the command as an action
        for i in range(n):
            obs_out[b, i, ip[7]] = np.float32(u[i, 0] / u_max)
            obs_out[b, i, ip[7] + 1] = np.float32(u[i, 1] / u_max)


@njit(**JIT)
def nominal_batch(stage, x, th, mi, groups, obs, obs_len, sites, radii, rsites, rradii,
                  rdiscs, rz, ep, nodes, nv, dist, targets, wp_world, steps, hist, hlen, left,
                  escapes, req, chain, slots, has_slots, sctg, offsets, hub, clock, ip, fp,
                  modes, active, plan_t, plan_w, cmd, rdist, tdist, escaping, start,
                  edges_out, edge_count, hints, lam_edges, lam_count, obs_out):
    """The nominal controller's step for the copies with ``active[b]`` (module docstring),
    after the env's step (``stage=1``) or after the caller started the escapes ``start``
    asked for (``stage=2``). Copy b plays map ``mi[b]`` of the stacked map constants
    (``envs.batch.BatchAdvance``'s); per copy: positions ``x`` (B, N, 2), the roadmap's
    node-to-node paths ``dist`` (B, V, V), the world's targets and its waypoints toward them
    ``wp_world`` (B, N, 2), ``steps`` (B,). State (updated): the stall history ``hist``
    (B, window + 1) with its length ``hlen``, the escape's steps ``left``, the escapes
    started ``escapes``, the pending request ``req``, the chain ``chain`` (B, N), the kept
    slots ``slots`` (B, N, 2) where ``has_slots``, their cost-to-go ``sctg`` (B, V, N), the
    scatter offsets, each map's hub ``hub`` (B, 2), the progress clock ``clock`` (B, 2)
    (best mean distance, its step). Outputs: the plan's targets and waypoints, the command
    ``cmd`` (B, N, 2), the region and task distances ``rdist``, ``tdist`` (B, N),
    ``escaping`` (B,), ``start``
    (B,), the plan's LOS graph ``edges_out`` (B, C, 2) with ``edge_count`` (B,) and the
    clock / scripted columns of ``obs_out`` (B, N, D) float32; ``hints`` (B, N, >= V + 1)
    int64 the copies' waypoint hints toward the plan (kept from step to step; any values
    give the same waypoints). ``lam_edges`` (B, C, 2), ``lam_count`` (B,): the LOS graph of
    each copy's state where the advance kept it (``env_batch``'s lambda_2 cache: its count
    >= 0 only for the graph of the state it just stepped to), else it is computed here."""
    for b in range(x.shape[0]):
        if active[b] and (stage == 1 or start[b] != 0):
            p = mi[b]
            _one(np.int64(b), stage, x, th, groups[p], map_obstacles(obs, obs_len, p), sites[p],
                 radii[p], rsites[p], rradii[p], rdiscs[p], rz[p], ep[p], nodes[p, :nv[p, 0]], dist,
                 targets, wp_world, steps, hist, hlen, left, escapes, req, chain, slots,
                 has_slots, sctg, offsets, hub, clock, ip, fp, modes, plan_t, plan_w, cmd,
                 rdist, tdist, escaping, start, edges_out, edge_count, hints, lam_edges,
                 lam_count, obs_out)


@njit(**JIT)
def nominal_commands(x, mi, groups, rz, targets, wp, edges, edge_count, fp):
    """The controller's command (B, N, 2) m/s of every copy toward ``targets`` through ``wp``
    (B, N, 2) (the plan's moved by the sub-goal actions) on the LOS graph ``edges`` (B, C, 2)
    of the copy's state (:func:`nominal_batch` kept them, ``edge_count`` (B,)): the env's
    ``policy.command`` (:func:`~.task_law.task_law`) of each copy."""
    out = np.empty_like(x)
    for b in range(x.shape[0]):
        p = mi[b]
        out[b] = task_law(x[b], targets[b], wp[b], groups[p], rz[p],
                          np.ascontiguousarray(edges[b, :edge_count[b]]), fp[3], fp[4], fp[5])
    return out

