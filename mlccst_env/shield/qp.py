r"""The filter's quadratic program, solved through ``qpsolvers``.

.. math::
    \min_u \; \sum_i \|u_i - \hat u_i\|^2 \quad \text{s.t.}\quad
    c_{i,r}^T u_i + c_{j,r}^T u_j \le b_r \;\; \forall r, \qquad u_i \in U \;\; \forall i

with U the speed set (box bounds, or ``normals @ u_i <= offset`` for the polygon). In qpsolvers'
form: ``P = I`` (2N x 2N), ``q = -u_hat``, ``G u <= h`` and ``lb <= u <= ub`` for the box.

:func:`solve_relaxed` adds one slack per connectivity row (range, LOS),
``G_c u - s <= h_c``, ``s >= 0``, with cost ``slack_weight * |s|^2`` and keeps the safety rows
hard; with the state safe, u = 0 and a large s are feasible, so it always has a solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..errors import ConfigError
from .barriers import HARD_KINDS, Rows, SpeedSet

__all__ = ["QPResult", "check_solver", "solve_projection", "solve_relaxed"]

# Tight tolerances: the rows encode h(x+) >= 0 exactly, so the solver must respect them.
_SOLVER_OPTIONS = {
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
    "clarabel": {"tol_feas": 1e-10, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10},
}
FEASIBILITY_TOL = 1e-7
# Every (unit-norm) row is tightened by this much before solving, so a solver that meets its
# own tolerance (~1e-9) never lands on the wrong side of the true row. u = 0 stays feasible
# while gamma h >= ROW_TIGHTENING |c|, i.e. until a robot is within ~1e-8 m of a limit.
ROW_TIGHTENING = 1e-7


@dataclass
class QPResult:
    """Solution of one QP: ``u`` (N, 2) or None, ``found``, and the solver's own times."""

    u: np.ndarray | None
    found: bool
    max_violation: float
    solve_time: float = 0.0


def check_solver(name: str) -> None:
    """Raise :class:`ConfigError` unless ``name`` is an installed qpsolvers backend."""
    if name not in qpsolvers.available_solvers:
        raise ConfigError(
            f"QP solver {name!r} is not installed; available: {sorted(qpsolvers.available_solvers)}"
            " (pip install 'mlccst_env[solvers]' adds osqp, clarabel, daqp)"
        )


def _row_scale(rows: Rows) -> np.ndarray:
    """1 / |row| (R,): unit rows keep proxqp's infeasibility detection honest."""
    norm = np.sqrt((rows.ci**2).sum(1) + (rows.cj**2).sum(1))
    return 1.0 / np.maximum(norm, 1e-12)


def _matrix(rows: Rows, n: int, sparse: bool):
    """G (R, 2N) of the rows, each scaled to unit norm (dense or CSC); see :func:`_rhs`."""
    r = len(rows)
    scale = _row_scale(rows)
    two = rows.j >= 0
    ridx = np.concatenate([np.repeat(np.arange(r), 2), np.repeat(np.flatnonzero(two), 2)])
    cidx = np.concatenate(
        [(2 * rows.i[:, None] + np.arange(2)).ravel(), (2 * rows.j[two][:, None] + np.arange(2)).ravel()]
    )
    vals = np.concatenate([
        (rows.ci * scale[:, None]).ravel(), (rows.cj[two] * scale[two, None]).ravel()
    ])
    g = sp.csc_matrix((vals, (ridx, cidx)), shape=(r, 2 * n))
    return g if sparse else g.toarray()


def _rhs(rows: Rows) -> np.ndarray:
    """Right-hand sides matching the unit-norm rows of :func:`_matrix`."""
    return rows.b * _row_scale(rows) - ROW_TIGHTENING


def _speed_rows(n: int, speed: SpeedSet, sparse: bool):
    """Polygon speed rows (N * sides, 2N), h; or (None, None) for the box."""
    if speed.kind == "box":
        return None, None
    g = sp.kron(sp.identity(n, format="csc"), sp.csc_matrix(speed.normals), format="csc")
    h = np.full(n * speed.sides, speed.offset)
    return (g if sparse else g.toarray()), h


def _options(solver: str, warm: bool) -> dict:
    opts = dict(_SOLVER_OPTIONS.get(solver, {}))
    if solver == "proxqp":
        # proxqp's default EQUALITY_CONSTRAINED_INITIAL_GUESS reports false primal
        # infeasibility on these problems (no equality rows); start from zero or the warm start.
        import proxsuite

        InitialGuess = proxsuite.proxqp.InitialGuess

        opts["initial_guess"] = (
            InitialGuess.WARM_START if warm else InitialGuess.NO_INITIAL_GUESS
        )
    return opts


def _solve_proxqp(P, q, G, h, lb, ub, initvals):
    """proxsuite's own API: qpsolvers' functional path cannot set ``eps_primal_inf``, and
    proxqp's default 1e-4 declares these (feasible) problems primal infeasible."""
    import proxsuite

    pq = proxsuite.proxqp
    n = len(q)
    n_in = 0 if G is None else G.shape[0]
    box = lb is not None
    module = pq.sparse if sp.issparse(P) or sp.issparse(G) else pq.dense
    qp = module.QP(n, 0, n_in, box) if module is pq.dense else module.QP(n, 0, n_in)
    st = qp.settings
    st.eps_abs, st.eps_rel = 1e-8, 0.0
    st.eps_primal_inf = st.eps_dual_inf = 1e-12
    st.max_iter = 2000
    st.initial_guess = (
        pq.InitialGuess.WARM_START if initvals is not None else pq.InitialGuess.NO_INITIAL_GUESS
    )
    lo = None if G is None else np.full(n_in, -1e20)
    if module is pq.dense:
        if box:
            qp.init(P, q, None, None, G, lo, h, lb, ub)
        else:
            qp.init(P, q, None, None, G, lo, h)
    else:
        if box:  # sparse backend: box as rows
            eye = sp.identity(n, format="csc")
            G = eye if G is None else sp.vstack([G, eye], format="csc")
            lo = np.concatenate([lo if lo is not None else [], lb])
            h = np.concatenate([h if h is not None else [], ub])
            qp = module.QP(n, 0, G.shape[0])
            qp.settings.eps_abs, qp.settings.eps_rel = st.eps_abs, 0.0
            qp.settings.eps_primal_inf = qp.settings.eps_dual_inf = 1e-12
            qp.settings.max_iter = st.max_iter
            qp.settings.initial_guess = st.initial_guess
        qp.init(sp.csc_matrix(P), q, None, None, None if G is None else sp.csc_matrix(G), lo, h)
    if initvals is not None:
        qp.solve(np.asarray(initvals, dtype=float), None, None)
    else:
        qp.solve()
    if qp.results.info.status != pq.QPSolverOutput.PROXQP_SOLVED:
        return None, 0.0
    return np.array(qp.results.x), float(qp.results.info.solve_time) * 1e-6


def _solve(P, q, G, h, lb, ub, solver, initvals):
    if solver == "proxqp":
        try:
            x, t = _solve_proxqp(P, q, G, h, lb, ub, initvals)
        except (RuntimeError, ValueError, TypeError):
            return None, 0.0
        if x is None or not np.all(np.isfinite(x)):
            return None, 0.0
        return x, t
    problem = qpsolvers.Problem(P, q, G, h, lb=lb, ub=ub)
    try:
        sol = qpsolvers.solve_problem(
            problem, solver=solver, initvals=initvals, **_options(solver, initvals is not None)
        )
    except Exception:  # noqa: BLE001 - any solver crash is reported as "not found"
        return None, 0.0
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        return None, 0.0
    return sol.x, float(getattr(sol, "solve_time", 0.0) or 0.0)


def _stack(blocks, sparse):
    blocks = [b for b in blocks if b is not None]
    return sp.vstack(blocks, format="csc") if sparse else np.vstack(blocks)


def solve_projection(
    u_hat: np.ndarray,
    rows: Rows,
    speed: SpeedSet,
    solver: str = "proxqp",
    sparse: bool = False,
    initvals: np.ndarray | None = None,
) -> QPResult:
    """Closest joint control to ``u_hat`` (N, 2) satisfying ``rows`` and the speed limit."""
    n = len(u_hat)
    P = sp.identity(2 * n, format="csc") if sparse else np.eye(2 * n)
    q = -u_hat.ravel()
    gs, hs = _speed_rows(n, speed, sparse)
    G = _stack([_matrix(rows, n, sparse), gs], sparse)
    h = np.concatenate([_rhs(rows), hs]) if hs is not None else _rhs(rows)
    if G.shape[0] == 0:
        G, h = None, None
    lb = ub = None
    if speed.kind == "box":
        lb, ub = np.full(2 * n, -speed.box), np.full(2 * n, speed.box)
    x0 = None if initvals is None else np.asarray(initvals, dtype=float).ravel()
    x, t = _solve(P, q, G, h, lb, ub, solver, x0)
    if x is None:
        return QPResult(None, False, np.inf)
    u = x.reshape(n, 2)
    viol = _violation(u, rows, speed)
    return QPResult(u, viol <= FEASIBILITY_TOL, viol, t)


def solve_relaxed(
    u_hat: np.ndarray,
    rows: Rows,
    speed: SpeedSet,
    solver: str = "proxqp",
    slack_weight: float = 1e4,
    sparse: bool = False,
) -> QPResult:
    """As :func:`solve_projection` with slack on the connectivity rows (safety stays hard)."""
    n = len(u_hat)
    soft = ~np.isin(rows.kind, HARD_KINDS)
    ns = int(soft.sum())
    hard_rows, soft_rows = rows.select(~soft), rows.select(soft)
    nv = 2 * n + ns
    P = sp.diags(np.concatenate([np.ones(2 * n), np.full(ns, slack_weight)]), format="csc")
    if not sparse:
        P = P.toarray()
    q = np.concatenate([-u_hat.ravel(), np.zeros(ns)])

    def pad(g, cols):  # append slack columns
        if g is None:
            return None
        extra = sp.csc_matrix((g.shape[0], cols)) if sparse else np.zeros((g.shape[0], cols))
        return sp.hstack([g, extra], format="csc") if sparse else np.hstack([g, extra])

    gs, hs = _speed_rows(n, speed, sparse)
    g_soft = _matrix(soft_rows, n, sparse)
    eye = -sp.identity(ns, format="csc") if sparse else -np.eye(ns)
    g_soft = sp.hstack([g_soft, eye], format="csc") if sparse else np.hstack([g_soft, eye])
    G = _stack([pad(_matrix(hard_rows, n, sparse), ns), g_soft, pad(gs, ns)], sparse)
    h = np.concatenate([_rhs(hard_rows), _rhs(soft_rows)] + ([hs] if hs is not None else []))
    lb = np.concatenate([np.full(2 * n, -np.inf), np.zeros(ns)])
    ub = np.full(nv, np.inf)
    if speed.kind == "box":
        lb[: 2 * n], ub[: 2 * n] = -speed.box, speed.box
    x, t = _solve(P, q, G, h, lb, ub, solver, None)
    if x is None:
        return QPResult(None, False, np.inf)
    u = x[: 2 * n].reshape(n, 2)
    viol = _violation(u, hard_rows, speed)
    return QPResult(u, viol <= FEASIBILITY_TOL, viol, t)


def _violation(u: np.ndarray, rows: Rows, speed: SpeedSet) -> float:
    """Largest violation of the rows and of the speed set at u (0 when all hold)."""
    worst = 0.0
    if len(rows):
        worst = max(worst, float(np.max(-rows.residual(u), initial=0.0)))
    if speed.kind == "box":
        worst = max(worst, float(np.max(np.abs(u) - speed.box, initial=0.0)))
    else:
        worst = max(worst, float(np.max(u @ speed.normals.T - speed.offset, initial=0.0)))
    return worst
