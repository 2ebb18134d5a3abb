"""B copies advanced in one compiled call, on one map or on maps of their own: :func:`env_batch`.

What ``LOSCoordinationEnv.advance`` does for one copy after the filter (or with no filter),
for every copy of a batched env at once, ``prange`` over the copies (each copy's arithmetic is
its own, so any thread count gives the same bits): the step of the single integrator or of
the unicycles (:mod:`.unicycle`, the env's own kernels) and the clip to the shrunk
workspace (``World.step``), the team figures, waypoints, observations and target
distances (:func:`~.team.team_step`, the env's own call), the held-edge and correction blocks
(``envs.observation.held_edge_features`` and the correction block), the task distances
(:func:`~.distances.task_distances`), the reward (progress, the subgroup-scope team term, the
disconnection penalty, the arrival terms and the shield's penalties, in the env's order of
operations) and the per-robot infos of the batched TorchRL env (its team and robot keys).

Oracle: each copy's own PettingZoo env, step for step (``tests/test_env_step_kernel.py`` and
the batched env's copy-for-copy test): the same kernels and numpy's operation order, so the
same bits. Every scalar the env computes in Python (``dt u_max``, ``c / u_max**2``) comes in
precomputed (``ep``: :data:`EP_FIELDS`), since Python's ``**`` and numba's may differ.

**Maps.** The map constants come stacked on a leading map axis (:data:`MAP_FIELDS`,
:class:`~.map_stack.MapStack`: the arrays whose length varies by map padded, their lengths in
``obs_len``, ``nv``, ``sg_len``), and copy b plays map ``mi[b]``: one map for every copy
(P = 1) or a map per copy (a new generated map per episode). Each copy slices its map's rows
back to the arrays a single map passes (C-contiguous views, so the same compiled helpers run
on them, and the same bits).

Also the ``time_left`` and ``in_region`` blocks and the ``scripted`` block of the plain
controller (``nominal="task"``: ``agents.TaskPolicy.command``). The columns of the progress
clock (``ip["clock"]``) and of another controller's scripted block (``ip["scripted"] ==
SCRIPTED_CALLER``: the escape controller, whose stall history is the caller's) are left for
the caller to fill (``envs.batch.BatchAdvance``, with :func:`.nominal.nominal_batch`). Not
covered (the batched env steps those copies in Python): the per-subgroup neighbour blocks, a
team-scope team reward, and a collision (its per-robot cost needs the exact collided set;
the kernel flags the copy).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._grid import HELPER, JIT
from .distances import _region_distances, task_distances
from .map_stack import map_obstacles, map_samples
from .task_law import task_law
from .team import team_step
from .unicycle import body_offset, offset, step_into

__all__ = ["EP_FIELDS", "INFO_ROWS", "IP_FIELDS", "MAP_FIELDS", "SCRIPTED_CALLER",
           "SCRIPTED_NONE", "SCRIPTED_TASK", "env_batch"]

#: the map constants of :func:`env_batch`, each with a leading map axis (``obs`` and
#: ``sgrid`` are tuples of such arrays, their lengths ``obs_len`` (P, 7) and ``sg_len``
#: (P, 3) as :class:`~.map_stack.MapStack` keeps them; ``nv`` (P, 1) the roadmap's node
#: count)
MAP_FIELDS = ("lo", "hi", "groups", "obs", "obs_len", "nodes", "nv", "sgrid", "sg_len",
              "sites", "radii", "rsites", "rradii", "rdiscs", "rz", "ep")

#: the float scalars of :func:`env_batch` (``ep``), in order
EP_FIELDS = ("dt", "progress_scale", "team_weight", "disconnect_penalty", "region_reward",
             "success_reward", "success_tol", "correction_coef", "intervention_penalty",
             "r_comm", "clearance", "held_step", "u_max", "r_safe_tol", "r_obs_tol",
             "progress_weight", "k_p", "k_c", "nominal_u_max", "projection_distance",
             "max_angular_velocity")
#: the integer switches of :func:`env_batch` (``ip``), in order
IP_FIELDS = ("reward_task", "k", "ko", "held", "correction", "with_lambda2", "num_subgroups",
             "time_left", "in_region", "scripted", "clock", "unicycle")
#: ``ip["scripted"]``: no block, the plain controller's block, a block left to the caller
SCRIPTED_NONE, SCRIPTED_TASK, SCRIPTED_CALLER = 0, 1, 2
#: the info rows :func:`env_batch` writes (the batched env's team keys, then its robot keys)
INFO_ROWS = ("connected", "lambda2", "all_subgroups_connected", "min_robot_distance",
             "min_obstacle_distance", "step", "subgroup", "subgroup_connected",
             "subgroup_lambda2", "target_distance", "task_distance", "cost")


@njit(**HELPER)
def _held_block(x: np.ndarray, tree: np.ndarray, count: int, h: int, r_comm: float,
                step: float, out: np.ndarray, col: int) -> None:
    """``envs.observation.held_edge_features`` of the first ``count`` edges of ``tree``
    (T, 2) into ``out[:, col:col + 4h]`` (float32): per robot its h incident edges with the
    smallest margin ``r_comm - |x_j - x_i|``, ties by partner, as (dx, dy, margin / step
    clipped to [-10, 10], 1)."""
    n = x.shape[0]
    for i in range(n):
        # the incident edges of i, kept sorted by (margin, partner): insertion, h is small
        best_m = np.empty(h)
        best_j = np.empty(h, dtype=np.int64)
        kept = 0
        for e in range(count):
            a, b = tree[e, 0], tree[e, 1]
            if a == i:
                j = b
            elif b == i:
                j = a
            else:
                continue
            dx, dy = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
            mg = r_comm - math.hypot(dx, dy)
            pos = kept
            while pos > 0 and (best_m[pos - 1] > mg
                               or (best_m[pos - 1] == mg and best_j[pos - 1] > j)):
                pos -= 1
            if pos >= h:
                continue
            last = min(kept, h - 1)
            for t in range(last, pos, -1):
                best_m[t], best_j[t] = best_m[t - 1], best_j[t - 1]
            best_m[pos], best_j[pos] = mg, j
            kept = min(kept + 1, h)
        for t in range(kept):
            j = best_j[t]
            c = col + 4 * t
            out[i, c] = np.float32(x[j, 0] - x[i, 0])
            out[i, c + 1] = np.float32(x[j, 1] - x[i, 1])
            out[i, c + 2] = np.float32(min(max(best_m[t] / step, -10.0), 10.0))
            out[i, c + 3] = np.float32(1.0)


@njit(**HELPER)
def _task_command(x, targets, wp, groups, rz, edges, k_p, k_c, u_max, scale, out, col):
    """``agents.TaskPolicy.command`` (:func:`.task_law.task_law`) divided by ``scale`` into
    ``out[:, col:col + 2]`` (float32)."""
    u = task_law(x, targets, wp, groups, rz, edges, k_p, k_c, u_max)
    for i in range(x.shape[0]):
        out[i, col] = np.float32(u[i, 0] / scale)
        out[i, col + 1] = np.float32(u[i, 1] / scale)


@njit(**HELPER)
def _region_inside(xb, groups, rsites, rradii, rdiscs, tol):
    """Bool (N,): each robot within ``tol`` of its success region
    (``world.success.region_distances``)."""
    return _region_distances(xb, groups, rsites, rradii, rdiscs) <= tol


@njit(**HELPER)
def _one(b, x, th, u, lo, hi, groups, obs, targets, tidx, nodes, ctg, sgrid, sites, radii,
         rsites, rradii, rdiscs, rz, prev, steps, max_cycles, trees, counts, u_hat,
         dev, corrected, ep, ip, obs_out, rew, trunc, info, collided, wp_out, lam_edges,
         lam_count, lam_vals, hints):
    """Copy b of :func:`env_batch`."""
    n = x.shape[1]
    dt = ep[0]
    xb = np.empty((n, 2))
    if ip[11]:  # World.step of unicycles: the step, the bodies clipped, their points
        l = ep[19]
        tn = np.empty(n)
        step_into(x[b], th[b], u[b], dt, l, ep[20], xb, tn)
        body = body_offset(xb, tn, l)
        for i in range(n):
            for c in range(2):
                body[i, c] = min(max(body[i, c], lo[c]), hi[c])
        xb = offset(body, tn, l)
        th[b] = tn
        body = body_offset(xb, tn, l)  # World.bodies: of the points
    else:
        for i in range(n):  # World.step: positions + dt * u, then the clip to the shrunk box
            for c in range(2):
                v = x[b, i, c] + dt * u[b, i, c]
                xb[i, c] = min(max(v, lo[c]), hi[c])
        body = xb
    x[b] = xb
    steps[b] += 1
    m, k, ko = ip[6], ip[1], ip[2]
    edges, connected, lam, flags, sub_lam, min_robot, min_obs, wp, base, dist = team_step(
        body, xb, targets[b], groups, m, obs, ep[9], tidx[b], nodes, ctg[b, :nodes.shape[0]],
        ep[10], sgrid, k, ko, np.bool_(ip[5] != 0), hints[b], lam_edges, lam_count, lam_vals,
        b)
    dim = base.shape[1]
    for i in range(n):
        wp_out[b, i, 0], wp_out[b, i, 1] = wp[i, 0], wp[i, 1]
        for c in range(dim):
            obs_out[b, i, c] = base[i, c]
    col = dim
    h = ip[3]
    if h > 0:
        for i in range(n):
            for c in range(col, col + 4 * h):
                obs_out[b, i, c] = np.float32(0.0)
        _held_block(xb, trees[b], counts[b], h, ep[9], ep[11], obs_out[b], col)
        col += 4 * h
    if ip[4]:
        for i in range(n):
            for c in range(2):
                obs_out[b, i, col + c] = np.float32((u[b, i, c] - u_hat[b, i, c]) / ep[12])
        col += 2
    if ip[7]:  # time_left: the share of the episode left
        left = np.float32(max(max_cycles[b] - steps[b], 0) / max_cycles[b])
        for i in range(n):
            obs_out[b, i, col] = left
        col += 1
    if ip[8]:  # in_region: the own flag, the team's share
        inside = _region_inside(xb, groups, rsites, rradii, rdiscs, ep[6])
        arrived = 0
        for i in range(n):
            arrived += 1 if inside[i] else 0
        share = np.float32(arrived / n)
        for i in range(n):
            obs_out[b, i, col] = np.float32(1.0 if inside[i] else 0.0)
            obs_out[b, i, col + 1] = share
        col += 2
    if ip[10]:  # the progress clock: its 2 columns are the caller's (envs.batch)
        col += 2
    if ip[9] == 1:  # the plain controller's command of this state
        _task_command(xb, targets[b], wp, groups, rz, edges, ep[16], ep[17], ep[18], ep[12],
                      obs_out[b], col)
        col += 2
    # reward: progress on the task (or slot) distance, as LOSCoordinationEnv._progress
    task = task_distances(xb, groups, sites, radii)
    d = task if ip[0] else dist
    p = np.empty(n)
    for i in range(n):
        p[i] = (prev[b, i] - d[i]) / ep[1]
        prev[b, i] = d[i]
        if ep[15] != 1.0:
            p[i] = ep[15] * p[i]
    wt = ep[2]
    if wt != 0.0:  # the subgroup's mean progress (np.bincount's order: by robot index)
        tot = np.zeros(m)
        cnt = np.zeros(m)
        for i in range(n):
            tot[groups[i]] += p[i]
            cnt[groups[i]] += 1.0
        for i in range(n):
            p[i] = (1.0 - wt) * p[i] + wt * (tot[groups[i]] / cnt[groups[i]])
    all_sub = True
    for g in range(m):
        all_sub = all_sub and flags[g]
    if ep[4] != 0.0 or ep[5] != 0.0:  # arrival: region_distances <= SUCCESS_TOL
        inside = _region_inside(xb, groups, rsites, rradii, rdiscs, ep[6])
        every = True
        for i in range(n):
            every = every and inside[i]
        for i in range(n):
            p[i] = p[i] + ep[4] * inside[i] + ep[5] * every
    cost = np.empty(n)
    for i in range(n):
        ok = flags[groups[i]] and connected
        cost[i] = 0.0 if ok else 1.0
        if ep[3] != 0.0:
            p[i] = p[i] - ep[3] * (0.0 if ok else 1.0)
        if ep[7] != 0.0 or ep[8] != 0.0:  # the shield's penalties (BatchShield.step's order)
            p[i] = p[i] - (ep[7] * dev[b, i] + ep[8] * corrected[b, i])
        rew[b, i] = p[i]
        cost[i] += 1.0 if corrected[b, i] else 0.0
    trunc[b] = steps[b] >= max_cycles[b]
    collided[b] = min_robot < ep[13] or min_obs < ep[14]
    for i in range(n):  # the batched env's info rows, float32 as it packs them
        g = groups[i]
        info[0, b, i] = np.float32(1.0 if connected else 0.0)
        info[1, b, i] = np.float32(lam)
        info[2, b, i] = np.float32(1.0 if all_sub else 0.0)
        info[3, b, i] = np.float32(min_robot)
        info[4, b, i] = np.float32(min_obs)
        info[5, b, i] = np.float32(steps[b])
        info[6, b, i] = np.float32(g)
        info[7, b, i] = np.float32(1.0 if flags[g] else 0.0)
        info[8, b, i] = np.float32(sub_lam[g])
        info[9, b, i] = np.float32(dist[i])
        info[10, b, i] = np.float32(task[i])
        info[11, b, i] = np.float32(cost[i])


@njit(parallel=True, **JIT)
def env_batch(x, th, u, mi, lo, hi, groups, obs, obs_len, targets, tidx, nodes, nv, ctg, sgrid,
              sg_len, sites, radii, rsites, rradii, rdiscs, rz, prev, steps, max_cycles, trees,
              counts, u_hat, dev, corrected, ep, ip, active, obs_out, rew, trunc, info,
              collided, wp_out, lam_edges, lam_count, lam_vals, hints):
    """Advance the copies with ``active[b]`` by the applied commands ``u`` (B, N, 2) m/s,
    in place and into the outputs (module docstring); copy b plays map ``mi[b]``.

    State (updated): positions ``x`` (B, N, 2) (unicycles, ``ip["unicycle"]``: look-ahead
    points, with headings ``th`` (B, N); else ``th`` is not read), the reward's last distances
    ``prev`` (B, N),
    ``steps`` (B,). Per copy: ``targets`` (B, N, 2), the waypoint table ``tidx`` (B, N) and
    ``ctg`` (B, V, T) (padded rows and columns unused), ``max_cycles`` (B,), the shield's tree
    ``trees`` (B, N - 1, 2) with ``counts`` (B,), the nominal ``u_hat``, ``dev`` (B, N) and
    ``corrected`` (B, N) bool (zeros without a shield). Per map (:data:`MAP_FIELDS`, leading
    axis P): ``lo``, ``hi`` (P, 2) the shrunk workspace, ``groups`` (P, N), the packed
    obstacles ``obs``, roadmap ``nodes`` (P, V, 2), sample grid ``sgrid``, task ``sites``
    (P, M, 2) / ``radii`` (P, M), the success regions ``rsites``, ``rradii``, ``rdiscs``,
    ``rz`` (P, M) bool the rendezvous subgroups (the plain controller's consensus, for the
    ``scripted`` block) and the scalars ``ep`` (P, :data:`EP_FIELDS`); the switches ``ip``
    (:data:`IP_FIELDS`) are every copy's. Outputs: observations ``obs_out`` (B, N, D)
    float32, rewards ``rew`` (B, N), ``trunc`` (B,) bool, ``info`` (:data:`INFO_ROWS`, B, N)
    float32, ``collided`` (B,) bool (the copy's minimum distances show a collision) and the
    next waypoints ``wp_out`` (B, N, 2). The lambda_2 figures of each copy's last graph are
    kept in ``lam_edges`` (B, C, 2) int64, ``lam_count`` (B,) int64 (its edge count, -1:
    none kept; a caller sets it after moving a copy to another state or map) and
    ``lam_vals`` (B, 1 + M): the same edges give the same figures, not computed again;
    ``hints`` (B, N, V + 1) int64 each copy's waypoint hints
    (:func:`~.waypoints.waypoints_hinted`: any values give the same waypoints)."""
    for b in prange(x.shape[0]):
        if active[b]:
            p = mi[b]
            # int64: the parallel loop's index is unsigned, its sequential typing signed; one
            # type, so _one compiles once (not once per index type)
            _one(np.int64(b), x, th, u, lo[p], hi[p], groups[p], map_obstacles(obs, obs_len, p),
                 targets, tidx, nodes[p, :nv[p, 0]], ctg, map_samples(sgrid, sg_len, p), sites[p],
                 radii[p], rsites[p], rradii[p], rdiscs[p], rz[p], prev, steps, max_cycles,
                 trees, counts, u_hat, dev, corrected, ep[p], ip, obs_out, rew, trunc, info,
                 collided, wp_out, lam_edges, lam_count, lam_vals, hints)
