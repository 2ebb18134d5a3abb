"""The filter's projection as an exact active set: :func:`solve_projection` (speed facets on
demand) and :func:`solve_active_set` (rows on demand), each a sequence of small QPs whose last
solution is the full problem's (the pruning tests compare against the full QP).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ... import kernels as K
from ..barriers import Rows
from ..speed import SpeedSet
from . import backends
from .assembly import (
    FEASIBILITY_TOL,
    ROW_TIGHTENING,
    facet_rows,
    row_matrix,
    row_rhs,
    stack,
    violation,
)
from .backends import SPARSE_NATIVE, resolve_solver, solve_qp
from .results import SOLVED, QPResult, QPSolution

__all__ = ["solve_active_set", "solve_projection"]


def nearest_facets(u: np.ndarray, speed: SpeedSet, spread: int = 1):
    """For each robot, the facet its direction points at and ``spread`` neighbours each side."""
    ang = np.arctan2(u[:, 1], u[:, 0])
    centre = np.floor(ang / (2 * np.pi / speed.sides)).astype(np.int64)  # facet k spans
    offs = np.arange(-spread, spread + 1)                                 # [k, k+1) * 2pi/n
    robots = np.repeat(np.arange(len(u)), len(offs))
    return robots, (centre[:, None] + offs[None]).ravel() % speed.sides


def solve_projection(
    u_hat: np.ndarray,
    rows: Rows,
    speed: SpeedSet,
    solver: str = "auto",
    sparse: bool | None = None,
    initvals: np.ndarray | None = None,
) -> QPResult:
    """Closest joint control to ``u_hat`` (N, 2) satisfying ``rows`` and the speed limit.

    The polygon speed limit is handled as an exact active set: the QP is first solved with
    the circumscribed box ``|u_ik| <= u_max`` (a relaxation, since the polygon lies inside it)
    plus the facets that ``u_hat``'s direction points at for robots that would reach the limit;
    facets the solution violates are added and the QP is solved again. The final solution
    satisfies every facet and is optimal for a relaxation, hence for the full problem. This
    keeps N * sides rows out of the QP (1,024 at N = 64) when only a few dozen matter.
    """
    n = len(u_hat)
    solver = resolve_solver(solver, 2 * n)
    if sparse is None:
        sparse = solver in SPARSE_NATIVE
    P = sp.identity(2 * n, format="csc") if sparse else np.eye(2 * n)
    q = -u_hat.ravel()
    g_rows, h_rows = row_matrix(rows, n, sparse), row_rhs(rows)
    x0 = None if initvals is None else np.asarray(initvals, dtype=float).ravel()
    box = speed.box
    if box is not None:
        lb, ub = np.full(2 * n, -box), np.full(2 * n, box)
        pairs = None
    else:
        lb, ub = np.full(2 * n, -speed.u_max), np.full(2 * n, speed.u_max)
        fast = np.linalg.norm(u_hat, axis=1) >= speed.offset
        r, f = nearest_facets(u_hat[fast], speed)
        pairs = set(zip(np.flatnonzero(fast)[r].tolist(), f.tolist(), strict=True))
    t_total = 0.0
    h: np.ndarray | None
    for _ in range(speed.sides + 1):
        if pairs:
            pr = np.array(sorted(pairs), dtype=np.int64)
            gs, hs = facet_rows(pr[:, 0], pr[:, 1], n, speed, sparse)
            G, h = stack([g_rows, gs], sparse), np.concatenate([h_rows, hs])
        else:
            G, h = g_rows, h_rows
        if G.shape[0] == 0:
            G, h = None, None
        sol = solve_qp(P, q, G, h, lb, ub, solver, x0)
        t_total += sol.solve_time
        if sol.x is None:
            return QPResult.failed(sol.message, t_total, sol.status)
        x = sol.x
        u = x.reshape(n, 2)
        if pairs is None:
            break
        over = u @ speed.normals.T - speed.offset > 1e-10
        if not over.any():
            break
        robots = np.flatnonzero(over.any(1))
        r, f = nearest_facets(u[robots], speed)
        worst = np.argmax(u[robots] @ speed.normals.T, axis=1)
        new = set(zip(robots[r].tolist(), f.tolist(), strict=True))
        new |= set(zip(robots.tolist(), worst.tolist(), strict=True))
        if new <= pairs:  # cannot happen for an exact solver; do not loop forever
            break
        pairs |= new
        x0 = x
    viol = violation(u, rows, speed)
    return QPResult(u, viol <= FEASIBILITY_TOL, viol, t_total)


def _dense_solve(q: np.ndarray, A: np.ndarray, bu: np.ndarray, bl: np.ndarray,
                 compiled: bool):
    """One working-set QP in daqp's bound layout: the compiled dual active set
    (:func:`mlccst_env.kernels.projection_qp`) when ``compiled`` and the problem has at most
    :data:`COMPILED_MAX_VARS` variables, daqp otherwise and whenever the compiled solver does
    not report an optimum (infeasible, nearly dependent rows, iteration limit: daqp decides)."""
    n = len(q)
    if compiled and n <= COMPILED_MAX_VARS:
        t0 = time.perf_counter()
        x, status, _ = K.projection_qp(q, A, bu, bl, COMPILED_TOL, 20 * (n + len(A)) + 50)
        if status == K.QP_OPTIMAL:
            return QPSolution(x, SOLVED, "", time.perf_counter() - t0)
    return backends.solve_daqp_bounds(_eye(n), q, A, bu, bl)


def _daqp_working(u_hat: np.ndarray, rows: Rows, work: np.ndarray, local: np.ndarray, k: int,
                  speed: SpeedSet, compiled: bool = False
                  ) -> tuple[np.ndarray | None, str, float, str]:
    """:func:`solve_projection` for the k working robots, assembled by one compiled call and
    solved by :func:`_dense_solve` (the compiled solver, daqp as its fallback; the same facet
    active set, in compiled steps). Returns (u (k, 2) or None, message, solve time, the
    backend's status)."""
    box = speed.box
    normals, offset = speed.normals, speed.offset
    if box is not None:
        bound, fr, ff = float(box), _NO_FACETS, _NO_FACETS
    else:
        bound = float(speed.u_max)
        fr, ff, _ = K.facet_update(u_hat, _NO_FACETS, _NO_FACETS, normals, offset, 1, True)
    q = -u_hat.ravel()
    t_total = 0.0
    uk = u_hat
    for _ in range(speed.sides + 1):
        A, bu, bl = K.dense_problem(rows.i, rows.ci, rows.j, rows.cj, rows.b, work, local, k,
                                    fr, ff, normals, offset, bound, ROW_TIGHTENING)
        sol = _dense_solve(q, A, bu, bl, compiled)
        t_total += sol.solve_time
        if sol.x is None:
            return None, sol.message, t_total, sol.status
        uk = sol.x.reshape(k, 2)
        if box is not None:
            break
        fr, ff, added = K.facet_update(uk, fr, ff, normals, offset, 1, False)
        if not added:  # no facet violated (or, impossible for an exact solver, none new)
            break
    return uk, "", t_total, SOLVED


_NO_FACETS = np.zeros(0, dtype=np.int64)
#: normalised residual below which a row enters the first working set (``solve_active_set``)
SCREEN = 0.02
#: robots per working-set QP when packing independent blocks (``kernels.row_components``):
#: a solver call costs ~20 us of Python at any size, a dense solve grows like k^3, so small
#: blocks share a call and large ones get their own (measured, benchmarks/bench_filter.py)
BATCH_ROBOTS = 16
_EYES: dict[int, np.ndarray] = {}
#: the compiled solver takes working-set QPs up to this many variables (measured against daqp
#: on the filter's sparse rows: 4-6x faster at 4-16 variables, 1.4x at 64, 2.7x slower at 128)
COMPILED_MAX_VARS = 64
#: the compiled solver's largest accepted violation of a (unit-norm) row; daqp's primal_tol is
#: 1e-10
COMPILED_TOL = 1e-12


def _eye(m: int) -> np.ndarray:
    eye = _EYES.get(m)
    if eye is None:
        eye = _EYES[m] = np.eye(m)
    return eye


def solve_active_set(
    u_hat: np.ndarray,
    rows: Rows,
    speed: SpeedSet,
    solver: str = "auto",
    screen: float = SCREEN,
    initvals: np.ndarray | None = None,
) -> QPResult:
    """:func:`solve_projection` on a working set of rows, grown until no row is violated.

    Rows are screened at the separable optimum ``u0 = nearest(u_hat)`` (the projection of
    u_hat onto the speed set): only rows with residual below ``screen`` (normalised) enter the
    first QP, and only the robots those rows touch are variables; every other robot keeps
    ``u0_i``. The objective is separable and each row holds one or two robots, so the robots
    linked by working rows form independent blocks, each solved as its own small QP
    (:func:`mlccst_env.kernels.row_components`; dense active-set cost grows like k^3). Rows
    the solution violates are added and the QP is solved again. The result satisfies every row
    and is optimal for a relaxation of the full problem, hence it is the full problem's
    solution (the pruning test compares against the full QP). With daqp (the
    ``auto`` choice up to 400 variables) each working-set QP is assembled in one compiled call;
    ``"compiled"`` solves it with the package's compiled dual active set up to
    :data:`COMPILED_MAX_VARS` variables (daqp beyond and as its fallback), ``"auto"`` and
    ``"daqp"`` with daqp.
    """
    n = len(u_hat)
    u_hat = np.ascontiguousarray(u_hat, dtype=np.float64)
    u0 = speed.nearest(u_hat)
    if len(rows) == 0:
        return QPResult(u0, True, 0.0)
    work = K.screen_rows(rows.i, rows.ci, rows.j, rows.cj, rows.b, u0, screen)
    box, _, normals, offset = speed._kernel_args
    t_total, viol = 0.0, np.inf
    u = u0
    for _ in range(len(rows) + 1):
        if not work.any():
            return QPResult(u, True, 0.0, t_total)
        u = u0.copy()
        robots, start, local, row_block = K.row_components(rows.i, rows.j, work, n,
                                                           BATCH_ROBOTS)
        for c in range(len(start) - 1):  # independent batches of blocks: one QP each
            members = robots[start[c]:start[c + 1]]
            k = len(members)
            block_rows = row_block == c if len(start) > 2 else work
            if resolve_solver(solver, 2 * k) == "daqp":
                uk, message, t, status = _daqp_working(u_hat[members], rows, block_rows,
                                                       local, k, speed,
                                                       solver == backends.COMPILED)
                t_total += t
                if uk is None:
                    return QPResult.failed(message, t_total, status)
            else:
                sub = rows.select(block_rows)
                j_local = np.where(sub.j >= 0, local[np.maximum(sub.j, 0)], -1)
                sub_local = Rows(local[sub.i], sub.ci, j_local, sub.cj, sub.b, sub.kind,
                                 sub.edge)
                x0 = None if initvals is None else np.asarray(initvals).reshape(n, 2)[members]
                sol = solve_projection(u_hat[members], sub_local, speed, solver, initvals=x0)
                t_total += sol.solve_time
                if sol.u is None:
                    return QPResult(None, False, np.inf, t_total, sol.message,
                                    sol.solver_failed)
                uk = sol.u
            u[members] = uk
        new, viol = K.qp_check(rows.i, rows.ci, rows.j, rows.cj, rows.b, u, work,
                               FEASIBILITY_TOL, box, normals, offset)  # grows work
        if not new:
            return QPResult(u, viol <= FEASIBILITY_TOL, viol, t_total)
    return QPResult(u, viol <= FEASIBILITY_TOL, viol, t_total)  # not reached: rows run out
