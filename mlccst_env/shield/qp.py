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

__all__ = ["QPResult", "check_solver", "solve_active_set", "solve_projection", "solve_relaxed"]

# Tight tolerances: the rows encode h(x+) >= 0 exactly, so the solver must respect them.
_SOLVER_OPTIONS = {
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
    "clarabel": {"tol_feas": 1e-10, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10},
    "daqp": {"primal_tol": 1e-10, "iter_limit": 5000},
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


AUTO_DENSE_MAX_VARS = 400  # measured: daqp (dense) wins below, clarabel (sparse) above


def resolve_solver(name: str, num_vars: int) -> str:
    """The backend for one QP: ``"auto"`` is daqp up to AUTO_DENSE_MAX_VARS variables and
    clarabel beyond (``benchmarks/bench_scale.py``: at N = 1,024 clarabel's sparse solve takes
    half of daqp's dense one, at N <= 256 daqp is 2-3x faster)."""
    if name != "auto":
        return name
    if num_vars > AUTO_DENSE_MAX_VARS and "clarabel" in qpsolvers.available_solvers:
        return "clarabel"
    return "daqp"


def check_solver(name: str) -> None:
    """Raise :class:`ConfigError` unless ``name`` is ``"auto"`` or an installed backend."""
    if name == "auto":
        if "daqp" not in qpsolvers.available_solvers:
            raise ConfigError("solver 'auto' needs daqp: pip install daqp")
        return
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
    ci, cj = rows.ci * scale[:, None], rows.cj[two] * scale[two, None]
    if not sparse:
        g = np.zeros((r, 2 * n))
        ar = np.arange(r)
        g[ar, 2 * rows.i] = ci[:, 0]
        g[ar, 2 * rows.i + 1] = ci[:, 1]
        t = ar[two]
        g[t, 2 * rows.j[two]] += cj[:, 0]
        g[t, 2 * rows.j[two] + 1] += cj[:, 1]
        return g
    ridx = np.concatenate([np.repeat(np.arange(r), 2), np.repeat(np.flatnonzero(two), 2)])
    cidx = np.concatenate(
        [(2 * rows.i[:, None] + np.arange(2)).ravel(),
         (2 * rows.j[two][:, None] + np.arange(2)).ravel()]
    )
    return sp.csc_matrix((np.concatenate([ci.ravel(), cj.ravel()]), (ridx, cidx)), shape=(r, 2 * n))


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


SPARSE_NATIVE = ("clarabel", "osqp", "scs", "piqp", "highs")


def _facet_rows(robots: np.ndarray, facets: np.ndarray, n: int, speed: SpeedSet, sparse: bool):
    """Rows ``normals[f] . u_r <= offset`` for the (robot, facet) pairs given."""
    k = len(robots)
    nv = speed.normals[facets]
    if sparse:
        ridx = np.repeat(np.arange(k), 2)
        cidx = (2 * robots[:, None] + np.arange(2)).ravel()
        g = sp.csc_matrix((nv.ravel(), (ridx, cidx)), shape=(k, 2 * n))
    else:
        g = np.zeros((k, 2 * n))
        g[np.arange(k), 2 * robots] = nv[:, 0]
        g[np.arange(k), 2 * robots + 1] = nv[:, 1]
    return g, np.full(k, speed.offset)


def _nearest_facets(u: np.ndarray, speed: SpeedSet, spread: int = 1):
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
    g_rows, h_rows = _matrix(rows, n, sparse), _rhs(rows)
    x0 = None if initvals is None else np.asarray(initvals, dtype=float).ravel()
    if speed.kind == "box":
        lb, ub = np.full(2 * n, -speed.box), np.full(2 * n, speed.box)
        pairs = None
    else:
        lb, ub = np.full(2 * n, -speed.u_max), np.full(2 * n, speed.u_max)
        fast = np.linalg.norm(u_hat, axis=1) >= speed.offset
        r, f = _nearest_facets(u_hat[fast], speed)
        pairs = set(zip(np.flatnonzero(fast)[r].tolist(), f.tolist(), strict=True))
    t_total = 0.0
    for _ in range(speed.sides + 1):
        if pairs:
            pr = np.array(sorted(pairs), dtype=np.int64)
            gs, hs = _facet_rows(pr[:, 0], pr[:, 1], n, speed, sparse)
            G, h = _stack([g_rows, gs], sparse), np.concatenate([h_rows, hs])
        else:
            G, h = g_rows, h_rows
        if G.shape[0] == 0:
            G, h = None, None
        x, t = _solve(P, q, G, h, lb, ub, solver, x0)
        t_total += t
        if x is None:
            return QPResult(None, False, np.inf)
        u = x.reshape(n, 2)
        if pairs is None:
            break
        over = u @ speed.normals.T - speed.offset > 1e-10
        if not over.any():
            break
        robots = np.flatnonzero(over.any(1))
        r, f = _nearest_facets(u[robots], speed)
        worst = np.argmax(u[robots] @ speed.normals.T, axis=1)
        new = set(zip(robots[r].tolist(), f.tolist(), strict=True))
        new |= set(zip(robots.tolist(), worst.tolist(), strict=True))
        if new <= pairs:  # cannot happen for an exact solver; do not loop forever
            break
        pairs |= new
        x0 = x
    viol = _violation(u, rows, speed)
    return QPResult(u, viol <= FEASIBILITY_TOL, viol, t_total)


def solve_active_set(
    u_hat: np.ndarray,
    rows: Rows,
    speed: SpeedSet,
    solver: str = "auto",
    screen: float = 0.02,
    initvals: np.ndarray | None = None,
) -> QPResult:
    """:func:`solve_projection` on a working set of rows, grown until no row is violated.

    Rows are screened at the separable optimum ``u0 = nearest(u_hat)`` (the projection of
    u_hat onto the speed set): only rows with residual below ``screen`` (normalised) enter the
    first QP, and only the robots those rows touch are variables; every other robot keeps
    ``u0_i``. Rows the solution violates are added and the QP is solved again. The result
    satisfies every row and is optimal for a relaxation of the full problem, hence it is the
    full problem's solution (the pruning test compares against the full QP).
    """
    n = len(u_hat)
    u0 = speed.nearest(u_hat)
    if len(rows) == 0:
        return QPResult(u0, True, 0.0)
    scale = _row_scale(rows)
    work = rows.residual(u0) * scale < screen
    t_total = 0.0
    u = u0
    for _ in range(len(rows) + 1):
        if not work.any():
            return QPResult(u, True, 0.0, t_total)
        sub = rows.select(work)
        robots = np.unique(np.concatenate([sub.i, sub.j[sub.j >= 0]]))
        local = np.full(n, -1, dtype=np.int64)
        local[robots] = np.arange(len(robots))
        # rows on the chosen robots only; a row's other robot outside the set is impossible
        j_local = np.where(sub.j >= 0, local[np.maximum(sub.j, 0)], -1)
        sub_local = Rows(local[sub.i], sub.ci, j_local,
                         sub.cj, sub.b, sub.kind, sub.edge)
        x0 = None if initvals is None else np.asarray(initvals).reshape(n, 2)[robots]
        res = solve_projection(u_hat[robots], sub_local, speed, solver, initvals=x0)
        t_total += res.solve_time
        if res.u is None:
            return QPResult(None, False, np.inf)
        u = u0.copy()
        u[robots] = res.u
        violated = rows.residual(u) * scale < -FEASIBILITY_TOL
        if not (violated & ~work).any():
            viol = _violation(u, rows, speed)
            return QPResult(u, viol <= FEASIBILITY_TOL, viol, t_total)
        work |= violated
    viol = _violation(u, rows, speed)
    return QPResult(u, viol <= FEASIBILITY_TOL, viol, t_total)


def solve_relaxed(
    u_hat: np.ndarray,
    rows: Rows,
    speed: SpeedSet,
    solver: str = "auto",
    slack_weight: float = 1e4,
    sparse: bool | None = None,
) -> QPResult:
    """As :func:`solve_projection` with slack on the connectivity rows (safety stays hard)."""
    n = len(u_hat)
    soft = ~np.isin(rows.kind, HARD_KINDS)
    solver = resolve_solver(solver, 2 * n + int(soft.sum()))
    if sparse is None:
        sparse = solver in SPARSE_NATIVE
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
