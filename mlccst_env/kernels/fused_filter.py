"""The filter's common case in one compiled call: :func:`filter_fast`.

``MLCCSTFilter.filter_checked`` (``shield/filter.py``) runs its stages as separate kernels with
Python between them. For the common case - a safe state, every working-set QP solved by daqp,
the step verified within its backtracks, no re-plan - this kernel runs the same kernels in the
same order on the same arrays: base check (:func:`~.verify.violations`), candidates
(:func:`~.candidates.candidate_graph`), tree (:func:`~.tree.tree_weights`,
:func:`~.tree.spanning_tree`; ``fixed``: :func:`~.candidates.edge_thickness` and the edge flags
of the stored tree), rows (:func:`~.qp.los_margins`, :func:`~.rows.barrier_rows`), the active
set of ``shield.qp.active_set.solve_active_set`` (:func:`~.qp.speed_nearest`,
:func:`~.qp.screen_rows`, :func:`~.qp.row_components`, :func:`~.qp.facet_update`,
:func:`~.qp.dense_problem`, daqp through :mod:`.daqp_bridge` or :func:`~.dense_qp.projection_qp`,
:func:`~.qp.qp_check`), the step's check (:func:`~.qp.speed_project`,
:func:`~.verify.verify_step`) and the report's figures (:func:`~.qp.report_figures`). Its
answers are the Python path's bit for bit (``tests/test_fused_filter.py`` compares them on
thousands of states).

Whenever the Python path would leave the common case the kernel returns ``slow = True`` and
nothing else: the caller then runs the Python path from the start, which takes the recovery
tiers exactly as before. The reasons (:data:`SLOW_REASONS`, the code it returns):

1. the state is already unsafe (a pair, obstacle or wall flag);
2. a hard row (safety, obstacle, wall) is violated at zero velocity (recovery rows);
3. a working-set QP was not solved (infeasible, daqp failed, or the bridge is off);
4. a block has more variables than daqp takes here (``auto``: clarabel's share);
5. the active set did not settle, or its answer is not feasible to ``FEASIBILITY_TOL``;
6. no halving of the step verified (the per-robot "stopped" search);
7. ``mlccst`` would re-plan the tree (a backtracked step broke an enforced edge);
8. a state or nominal entry is not finite (``MLCCSTFilter.__call__`` leaves that check to the
   kernel: the caller names the entry and raises).

**Two entry points, one definition.** :func:`filter_fast` (one filter) and
:func:`filter_batch` (B copies) both wrap :func:`_filter_one`, so they cannot drift apart.
Making the single call ``filter_batch`` at B = 1 (issue 33, item 5) was built and measured
in one run: the whole warm-up compiled in 0.92x the time (64.4 -> 59.0 s wall, one process,
an empty cache: most of ``filter_fast``'s compile is ``_filter_one`` itself, which then
compiles inside ``filter_batch``), but every ``filt(x, u_hat)`` call at N = 8 took 2.6 us
(16 %) longer (16.5 -> 19.1 us: more arguments and returned arrays to box). The filter's
public call is the library's hot path for every PettingZoo user; a one-time 5 s is not
worth 16 % of it, so both entry points stay.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT
from .candidates import candidate_graph, edge_thickness
from .daqp_bridge import daqp_solve
from .dense_qp import OPTIMAL, projection_qp
from .map_stack import OBSTACLE_LAYOUT, SAMPLE_GRID_LAYOUT, MapStack, map_obstacles, map_samples
from .qp import (
    dense_problem,
    facet_update,
    los_margins,
    qp_check,
    report_figures,
    row_components,
    screen_rows,
    speed_nearest,
    speed_project,
)
from .rows import LOS, barrier_rows
from .tree import spanning_tree, tree_weights
from .unicycle import body_problem, velocity_of
from .verify import verify_from, violations

__all__ = ["FAST", "FILTER_ARGS", "FILTER_LAYOUT", "FIXED", "FP_FIELDS", "IP_FIELDS", "MCCST",
           "MLCCST", "NON_FINITE", "SLOW_REASONS", "filter_batch", "filter_fast", "stack_filters"]

#: the names of a filter set-up's arguments (``shield.fast.FastPath.args``, in order)
FILTER_ARGS = ("obs", "sgrid", "fp", "ip", "rp", "verts", "normals", "vp", "mean", "cov",
               "settings")
#: how :func:`filter_batch` takes them stacked over maps (:class:`~.map_stack.MapStack`)
FILTER_LAYOUT = {"obs": OBSTACLE_LAYOUT, "sgrid": SAMPLE_GRID_LAYOUT, "fp": None, "ip": None,
                 "rp": None, "verts": None, "normals": None, "vp": None, "mean": None,
                 "cov": None, "settings": None}

MLCCST, FIXED, MCCST = 0, 1, 2  # method codes
#: solver modes: daqp for blocks up to ``max_daqp_vars``; ``compiled``: projection_qp first
SOLVER_DAQP, SOLVER_COMPILED = 0, 1
FAST = 0
SLOW_REASONS = ("", "unsafe state", "hard row violated at zero velocity",
                "working-set QP not solved", "block beyond daqp's size", "active set unsettled",
                "no halving verified", "mlccst re-plan", "non-finite input")
NON_FINITE = 8
#: the float parameters (``fp``) and int parameters (``ip``) of :func:`filter_fast`
FP_FIELDS = ("r_comm", "cap", "fraction", "delta_floor", "delta", "gamma", "los_weight",
             "los_reach", "los_cap", "box", "offset", "u_max", "tighten", "feasibility_tol",
             "screen", "dt", "corrected_tol", "compiled_tol")
IP_FIELDS = ("method", "uses_los", "has_samples", "wall", "exact", "prune", "solver",
             "max_daqp_vars", "compiled_max_vars", "batch", "max_backtracks", "sides",
             "bridge_ok", "kinds", "slide")
_RECOVERABLE = 2  # row kinds 0..2 (safety, obstacle, wall) are hard: b < 0 needs recovery


@njit(**HELPER)
def _dense_solve(q, A, bu, bl, compiled, compiled_max, compiled_tol, settings, bridge_ok):
    """``shield.qp.active_set._dense_solve``: ``(x, ok)``."""
    n = q.shape[0]
    if compiled and n <= compiled_max:
        x, status, _ = projection_qp(q, A, bu, bl, compiled_tol,
                                     20 * (n + A.shape[0]) + 50)
        if status == OPTIMAL:
            return x, True
    if not bridge_ok:
        return q, False
    H = np.eye(n)
    x, flag = daqp_solve(H, q, A, bu, bl, settings)
    if flag <= 0:
        return x, False
    for v in range(n):
        if not np.isfinite(x[v]):
            return x, False
    return x, True


@njit(**HELPER)
def _working_block(u_hat_m, i, ci, j, cj, b, block_rows, local, k, box, verts, normals,
                   offset, u_max, sides, tighten, compiled, compiled_max, compiled_tol,
                   settings, bridge_ok):
    """``shield.qp.active_set._daqp_working`` for one batch of blocks: ``(uk (k, 2), ok)``."""
    none = np.zeros(0, dtype=np.int64)
    if box > 0.0:
        bound = box
        fr, ff = none, none
    else:
        bound = u_max
        fr, ff, _ = facet_update(u_hat_m, none, none, normals, offset, np.int64(1),
                                 np.bool_(True))
    q = -u_hat_m.ravel()
    uk = u_hat_m
    for _ in range(sides + 1):
        A, bu, bl = dense_problem(i, ci, j, cj, b, block_rows, local, k, fr, ff, normals,
                                  offset, bound, tighten)
        x, ok = _dense_solve(q, A, bu, bl, compiled, compiled_max, compiled_tol, settings,
                             bridge_ok)
        if not ok:
            return uk, False
        uk = x.reshape(k, 2)
        if box > 0.0:
            break
        fr, ff, added = facet_update(uk, fr, ff, normals, offset, np.int64(1),
                                     np.bool_(False))
        if not added:
            break
    return uk, True


@njit(**HELPER)
def _active_set(u_hat, i, ci, j, cj, b, box, verts, normals, offset, fp, ip, settings):
    """``shield.qp.active_set.solve_active_set`` with daqp (or the compiled solver):
    ``(u (N, 2), code)``, code :data:`FAST` or a slow reason."""
    n = u_hat.shape[0]
    u0 = speed_nearest(u_hat, box, verts, normals, offset)
    if b.shape[0] == 0:
        return u0, FAST
    u_max, tighten, feas_tol, screen, compiled_tol = fp[11], fp[12], fp[13], fp[14], fp[17]
    compiled = ip[6] == SOLVER_COMPILED
    max_daqp, compiled_max, batch, sides, bridge_ok = ip[7], ip[8], ip[9], ip[11], ip[12] != 0
    work = screen_rows(i, ci, j, cj, b, u0, screen)
    u = u0
    for _ in range(b.shape[0] + 1):
        if not work.any():
            return u, FAST
        u = u0.copy()
        robots, start, local, row_block = row_components(i, j, work, n, batch)
        batches = start.shape[0] - 1
        for c in range(batches):
            members = robots[start[c]:start[c + 1]]
            k = members.shape[0]
            if 2 * k > max_daqp:
                return u, 4
            block_rows = (row_block == c) if batches > 1 else work
            uk, ok = _working_block(u_hat[members], i, ci, j, cj, b, block_rows, local, k, box,
                                    verts, normals, offset, u_max, sides, tighten, compiled,
                                    compiled_max, compiled_tol, settings, bridge_ok)
            if not ok:
                return u, 3
            for r in range(k):
                u[members[r], 0] = uk[r, 0]
                u[members[r], 1] = uk[r, 1]
        new, viol = qp_check(i, ci, j, cj, b, u, work, feas_tol, box, normals, offset)
        if not new:
            return u, FAST if viol <= feas_tol else 5
    return u, 5


@njit(**JIT)
def filter_fast(x: np.ndarray, u_hat: np.ndarray, dirs: np.ndarray, groups: np.ndarray,
                sizes: np.ndarray, fixed_tree: np.ndarray, fixed_state: int, obs, sgrid,
                fp: np.ndarray, ip: np.ndarray, rp: np.ndarray, verts: np.ndarray,
                normals: np.ndarray, vp: np.ndarray, mean: np.ndarray, cov: np.ndarray,
                settings: np.ndarray):
    """One call of the filter on the common case: :func:`_filter_one` (its docstring has
    the arguments and outputs)."""
    return _filter_one(x, u_hat, dirs, groups, sizes, fixed_tree, fixed_state, obs, sgrid, fp,
                       ip, rp, verts, normals, vp, mean, cov, settings)


def stack_filters(args: list[tuple]) -> MapStack:
    """The set-ups ``args`` (each a ``FastPath.args`` tuple, one per map) stacked for
    :func:`filter_batch`."""
    return MapStack([dict(zip(FILTER_ARGS, a, strict=True)) for a in args], FILTER_LAYOUT)


@njit(**JIT)
def filter_batch(x: np.ndarray, u_hat: np.ndarray, dirs: np.ndarray, groups: np.ndarray,
                 sizes: np.ndarray,
                 fixed_trees: np.ndarray, fixed_counts: np.ndarray, fixed_state: np.ndarray,
                 mi: np.ndarray, obs, obs_len: np.ndarray, sgrid, sg_len: np.ndarray,
                 fp: np.ndarray, ip: np.ndarray, rp: np.ndarray, verts: np.ndarray,
                 normals: np.ndarray, vp: np.ndarray, mean: np.ndarray, cov: np.ndarray,
                 settings: np.ndarray):
    """:func:`_filter_one` for B copies (the batched env), copy b on map ``mi[b]`` of the
    stacked set-ups (:func:`stack_filters`: one for every copy, or one per copy): states
    ``x`` and nominals ``u_hat`` (B, N, 2), unicycles' unit headings ``dirs`` (B, N, 2)
    (single integrators: (B, 0, 2)), the ``fixed`` trees (B, N - 1, 2) with their edge
    counts (B,) and states (B,). Returns ``(code (B,), u (B, N, 2), status (B,), backtracks
    (B,), tree (B, N - 1, 2) padded with -1, tree count (B,), broken count (B,), deviation
    (B, N), corrected (B, N) bool, spans (B, M) bool)``; a copy with a nonzero code (a slow
    reason) needs the Python path and its other rows mean nothing."""
    b_count, n = x.shape[0], x.shape[1]
    m = sizes.shape[0]
    code = np.zeros(b_count, dtype=np.int64)
    u = np.zeros((b_count, n, 2))
    status = np.zeros(b_count, dtype=np.int64)
    back = np.zeros(b_count, dtype=np.int64)
    trees = np.full((b_count, max(n - 1, 0), 2), -1, dtype=np.int64)
    counts = np.zeros(b_count, dtype=np.int64)
    broken = np.zeros(b_count, dtype=np.int64)
    dev = np.zeros((b_count, n))
    corrected = np.zeros((b_count, n), dtype=np.bool_)
    spans = np.zeros((b_count, m), dtype=np.bool_)
    for b in range(b_count):
        p = mi[b]
        out = _filter_one(np.ascontiguousarray(x[b]), np.ascontiguousarray(u_hat[b]),
                          np.ascontiguousarray(dirs[b]), groups,
                          sizes, np.ascontiguousarray(fixed_trees[b, :fixed_counts[b]]),
                          fixed_state[b], map_obstacles(obs, obs_len, p),
                          map_samples(sgrid, sg_len, p), fp[p], ip[p], rp[p], verts[p],
                          normals[p], vp[p], mean[p], cov[p], settings[p])
        code[b] = out[0]
        if out[0] != FAST:
            continue
        u[b] = out[1]
        status[b], back[b] = out[2], out[3]
        tree = out[4]
        counts[b] = tree.shape[0]
        trees[b, :tree.shape[0]] = tree
        broken[b] = out[5].shape[0]
        dev[b] = out[11]
        corrected[b] = out[13]
        spans[b] = out[14]
    return code, u, status, back, trees, counts, broken, dev, corrected, spans


@njit(**HELPER)
def _filter_one(x, u_hat, dirs, groups, sizes, fixed_tree, fixed_state, obs, sgrid, fp, ip,
                rp, verts, normals, vp, mean, cov, settings):
    """One call of the filter on the common case (module docstring).

    Inputs: bodies ``x`` and nominal ``u_hat`` (N, 2) float64; ``dirs`` the unit headings
    (N, 2) of unicycle bodies, or (0, 2) for single integrators; ``groups`` (N,), ``sizes``
    (M,) int64; ``fixed_tree`` (T, 2) int64 and ``fixed_state`` (0: not ``fixed`` or no tree
    stored yet, 1: use the stored tree); the filter's packed obstacles, sample grid, row and
    verify parameters, speed set (``verts``, ``normals``), sample moments, daqp settings; the
    scalars ``fp`` (:data:`FP_FIELDS`) and ``ip`` (:data:`IP_FIELDS`).

    Returns ``(code, u (N, 2), status (0 optimal, 1 backtracked), backtracks, tree (T, 2),
    broken (B, 2), rows_total, rows_kept, row_counts (kinds,), candidates, penalised,
    deviation (N,), mean deviation, corrected (N,) bool, spans (M,) bool)``; with ``code`` a
    slow reason (:data:`SLOW_REASONS`) only ``code`` means anything.
    """
    n = x.shape[0]
    r_comm, cap, fraction, delta_floor, delta = fp[0], fp[1], fp[2], fp[3], fp[4]
    gamma, los_weight, los_reach, los_cap = fp[5], fp[6], fp[7], fp[8]
    box, offset, dt, corrected_tol = fp[9], fp[10], fp[15], fp[16]
    method = ip[0]
    uses_los, has_samples, wall, exact, prune = ip[1] != 0, ip[2] != 0, ip[3] != 0, \
        ip[4] != 0, ip[5] != 0
    max_backtracks, kinds = ip[10], ip[13]
    unicycle = dirs.shape[0] > 0
    no_edges = np.zeros((0, 2), dtype=np.int64)
    m = sizes.shape[0]
    dummy = (np.zeros((n, 2)), np.int64(0), np.int64(0), no_edges, no_edges, np.int64(0),
             np.int64(0), np.zeros(kinds, dtype=np.int64), np.int64(0), np.int64(0),
             np.zeros(n), 0.0, np.zeros(n, dtype=np.bool_), np.zeros(m, dtype=np.bool_))
    for r in range(n):  # the caller may leave the finite check to this call
        if not (math.isfinite(x[r, 0]) and math.isfinite(x[r, 1])
                and math.isfinite(u_hat[r, 0]) and math.isfinite(u_hat[r, 1])):
            return (np.int64(NON_FINITE),) + dummy
    # base check: an unsafe state takes the recovery path
    if violations(x, no_edges, obs, vp, wall, np.bool_(False)).any():
        return (np.int64(1),) + dummy
    edges, delta_c, penalised, _ = candidate_graph(x, r_comm, obs, sgrid, uses_los, cap,
                                                   fraction, delta_floor, delta)
    if method == FIXED and fixed_state == 1:
        tree = fixed_tree
        _, delta_t, _ = edge_thickness(x, tree, obs, sgrid, cap, fraction, delta_floor, delta,
                                       uses_los)
        flags = violations(x, tree, obs, vp, wall, uses_los)
        broken = flags[3:]
    else:
        v_hat = velocity_of(dirs, u_hat) if unicycle else u_hat
        w = tree_weights(x, v_hat, edges, delta_c, r_comm, gamma, mean, cov,
                         uses_los and has_samples)
        tree, index = spanning_tree(n, edges, groups, w, penalised)
        delta_t = delta_c[index]
        broken = np.zeros(tree.shape[0], dtype=np.bool_)
    intact = ~broken
    live = tree[intact]
    live_delta = delta_t[intact]
    broken_edges = tree[broken]
    # rows
    t_live = live.shape[0]
    f = sgrid[0].shape[0]
    total = n * (n - 1) // 2 + n * f + (4 * n if wall else 0) + t_live
    if uses_los and f > 0:
        total += t_live * f
    los = uses_los and has_samples and t_live > 0
    margin = los_margins(live_delta, los_weight, los_reach, los_cap) if los else live_delta
    i, ci, j, cj, b, kind, edge, _ = barrier_rows(x, live, live_delta, margin, sgrid, rp, box,
                                                  verts, wall, los, exact, prune)
    for r in range(b.shape[0]):
        if b[r] < 0.0 and kind[r] <= _RECOVERABLE:
            return (np.int64(2),) + dummy
    target = u_hat
    if unicycle:  # shield.rows.problem_rows and the filter's sliding target
        if ip[14] != 0:  # first the bodies' motion as if they could slide
            target, code = _active_set(u_hat, i, ci, j, cj, b, box, verts, normals, offset,
                                       fp, ip, settings)
            if code != FAST:
                return (np.int64(code),) + dummy
        # the body map, LOS rows held at rate 0, pruned (no recovery rows here)
        i, ci, j, cj, b, kind, edge = body_problem(i, ci, j, cj, b, kind, edge, dirs,
                                                   np.int64(LOS), np.int64(-1), 0.0,
                                                   np.bool_(True), box, verts)
    # the QP on its working set
    u_qp, code = _active_set(target, i, ci, j, cj, b, box, verts, normals, offset, fp, ip,
                             settings)
    if code != FAST:
        return (np.int64(code),) + dummy
    # the step, checked exactly on the bodies' motion (single integrator: u itself;
    # unicycle: h h^T u)
    u_in = speed_project(u_qp, box, normals, offset)
    v_in = velocity_of(dirs, u_in) if unicycle else u_in
    # x raised no flag (the base check above): verify_step without computing them again
    _, k, failed = verify_from(x, v_in, live, obs, vp, wall, uses_los, dt, max_backtracks,
                               np.bool_(True))
    if k > max_backtracks:
        return (np.int64(6),) + dummy
    if k > 0 and method == MLCCST and failed.any():
        return (np.int64(7),) + dummy
    u = u_in * 0.5**k
    dev, mean_dev, change, spans = report_figures(u, u_hat, tree, groups, sizes, box, verts,
                                                  normals, offset)
    corrected = change > corrected_tol
    counts = np.zeros(kinds, dtype=np.int64)
    for r in range(kind.shape[0]):
        counts[kind[r]] += 1
    status = np.int64(1) if k > 0 else np.int64(0)
    return (np.int64(FAST), u, status, np.int64(k), tree, broken_edges, np.int64(total),
            np.int64(b.shape[0]), counts, np.int64(edges.shape[0]),
            np.int64(penalised.sum()), dev, mean_dev, corrected, spans)
