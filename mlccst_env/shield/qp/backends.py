"""One QP through one backend: :func:`solve_qp` returns a :class:`QPSolution`, never raises.

Backends: any installed qpsolvers solver (``qpsolvers.solve_problem``), and proxqp through
proxsuite's own API (qpsolvers' functional path cannot set ``eps_primal_inf``, and proxqp's
default 1e-4 declares these feasible problems primal infeasible). ``"auto"`` picks daqp up to
:data:`AUTO_DENSE_MAX_VARS` variables and clarabel beyond (measured, ``benchmarks/``);
``"compiled"`` is ``"auto"`` with the working-set QPs solved by the package's own compiled
dual active set (``shield.qp.active_set``).

Whatever a backend does - raise, return None, a wrong-length or non-finite vector - the call
comes back as a solution with status ``"failed"`` and a one-line message naming the backend,
so the filter's fallbacks (and ``env.step``) never see an exception.
"""

from __future__ import annotations

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ...errors import ConfigError, interrupt_of
from ...kernels.daqp_bridge import ITER_LIMIT as DAQP_ITER_LIMIT
from ...kernels.daqp_bridge import PRIMAL_TOL as DAQP_PRIMAL_TOL
from .results import FAILED, INFEASIBLE, SOLVED, QPSolution

__all__ = ["AUTO_DENSE_MAX_VARS", "COMPILED", "SPARSE_NATIVE", "check_solver", "resolve_solver",
           "solve_daqp_bounds", "solve_qp"]

# Tight tolerances: the rows encode h(x+) >= 0 exactly, so the solver must respect them.
SOLVER_OPTIONS = {
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
    "clarabel": {"tol_feas": 1e-10, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10},
    # the compiled filter's daqp calls use the same (kernels.daqp_bridge)
    "daqp": {"primal_tol": DAQP_PRIMAL_TOL, "iter_limit": DAQP_ITER_LIMIT},
}
AUTO_DENSE_MAX_VARS = 400  # measured: daqp (dense) wins below, clarabel (sparse) above
#: backends that take sparse matrices natively (the others get dense arrays)
SPARSE_NATIVE = ("clarabel", "osqp", "scs", "piqp", "highs")


#: the filter's own compiled solver (``kernels.projection_qp``) for the working-set QPs, daqp
#: for everything else and as its fallback; not a qpsolvers name
COMPILED = "compiled"


def resolve_solver(name: str, num_vars: int) -> str:
    """The backend for one QP: ``"auto"`` (and ``"compiled"``, whose own solver only takes the
    working-set QPs, ``solve_active_set``) is daqp up to AUTO_DENSE_MAX_VARS variables and
    clarabel beyond (``benchmarks/bench_scale.py``: at N = 1,024 clarabel's sparse solve takes
    half of daqp's dense one, at N <= 256 daqp is 2-3x faster)."""
    if name not in ("auto", COMPILED):
        return name
    if num_vars > AUTO_DENSE_MAX_VARS and "clarabel" in qpsolvers.available_solvers:
        return "clarabel"
    return "daqp"


def check_solver(name: str) -> None:
    """Raise :class:`ConfigError` unless ``name`` is ``"auto"``, ``"compiled"`` or an
    installed backend."""
    if name in ("auto", COMPILED):
        if "daqp" not in qpsolvers.available_solvers:
            raise ConfigError(f"solver {name!r} needs daqp: pip install daqp")
        return
    if name not in qpsolvers.available_solvers:
        raise ConfigError(
            f"QP solver {name!r} is not installed; available: {sorted(qpsolvers.available_solvers)}"
            " (pip install 'mlccst_env[solvers]' adds osqp)"
        )


def _options(solver: str, warm: bool) -> dict:
    opts = dict(SOLVER_OPTIONS.get(solver, {}))
    if solver == "proxqp":
        # proxqp's default EQUALITY_CONSTRAINED_INITIAL_GUESS reports false primal
        # infeasibility on these problems (no equality rows); start from zero or the warm start.
        import proxsuite

        guess = proxsuite.proxqp.InitialGuess
        opts["initial_guess"] = guess.WARM_START if warm else guess.NO_INITIAL_GUESS
    return opts


def _solve_proxqp(P, q, G, h, lb, ub, initvals) -> QPSolution:
    import proxsuite

    pq = proxsuite.proxqp
    n = len(q)
    n_in = 0 if G is None else G.shape[0]
    box = lb is not None
    module = pq.sparse if sp.issparse(P) or sp.issparse(G) else pq.dense
    qp = module.QP(n, 0, n_in, box) if module is pq.dense else module.QP(n, 0, n_in)
    guess = pq.InitialGuess.WARM_START if initvals is not None else pq.InitialGuess.NO_INITIAL_GUESS
    lo = None if G is None else np.full(n_in, -1e20)
    if module is pq.sparse and box:  # the sparse backend takes the box as rows
        eye = sp.identity(n, format="csc")
        G = eye if G is None else sp.vstack([G, eye], format="csc")
        lo = np.concatenate([lo if lo is not None else [], lb])
        h = np.concatenate([h if h is not None else [], ub])
        qp = module.QP(n, 0, G.shape[0])
    st = qp.settings
    st.eps_abs, st.eps_rel = 1e-8, 0.0
    st.eps_primal_inf = st.eps_dual_inf = 1e-12
    st.max_iter = 2000
    st.initial_guess = guess
    if module is pq.dense:
        args = (P, q, None, None, G, lo, h) + ((lb, ub) if box else ())
        qp.init(*args)
    else:
        qp.init(sp.csc_matrix(P), q, None, None, None if G is None else sp.csc_matrix(G), lo, h)
    if initvals is not None:
        qp.solve(np.asarray(initvals, dtype=float), None, None)
    else:
        qp.solve()
    status = qp.results.info.status
    if status != pq.QPSolverOutput.PROXQP_SOLVED:
        infeasible = status == pq.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE
        return QPSolution(None, INFEASIBLE if infeasible else FAILED, f"proxqp: {status}")
    return QPSolution(np.array(qp.results.x), SOLVED, "",
                      float(qp.results.info.solve_time) * 1e-6)


def _daqp_raw(H, q, A, bupper, blower) -> QPSolution:
    """daqp in its own form: ``min 1/2 x^T H x + q^T x`` s.t. ``blower <= [x_:ms; A x] <=
    bupper`` (the first ``len(bupper) - len(A)`` entries bound x itself)."""
    import daqp

    x, _, exitflag, info = daqp.solve(H, q, A, bupper, blower,
                                      np.zeros(len(bupper), dtype=np.intc),
                                      **SOLVER_OPTIONS["daqp"])
    if exitflag <= 0:
        return QPSolution(None, INFEASIBLE if exitflag == -1 else FAILED,
                          f"daqp: exit flag {exitflag}")
    return QPSolution(x, SOLVED, "", float(info.get("solve_time", 0.0)))


def _solve_daqp(P, q, G, h, lb, ub, initvals) -> QPSolution:
    """daqp called directly for dense problems (qpsolvers' per-call checks cost more than the
    solve at the filter's sizes); the same settings as through qpsolvers."""
    n = len(q)
    m = 0 if G is None else G.shape[0]
    ms = 0 if ub is None else n
    bupper = np.empty(ms + m)
    blower = np.full(ms + m, -1e30)
    if ms:
        bupper[:ms] = ub
        blower[:ms] = lb
    if m:
        bupper[ms:] = h
    A = G if m else np.zeros((0, n))
    return _daqp_raw(np.ascontiguousarray(P, dtype=np.float64),
                     np.ascontiguousarray(q, dtype=np.float64),
                     np.ascontiguousarray(A, dtype=np.float64), bupper, blower)


def _backend(P, q, G, h, lb, ub, solver, initvals) -> QPSolution:
    if solver == "proxqp":
        return _solve_proxqp(P, q, G, h, lb, ub, initvals)
    if solver == "daqp" and not (sp.issparse(P) or sp.issparse(G)):
        return _solve_daqp(P, q, G, h, lb, ub, initvals)
    problem = qpsolvers.Problem(P, q, G, h, lb=lb, ub=ub)
    sol = qpsolvers.solve_problem(problem, solver=solver, initvals=initvals,
                                  **_options(solver, initvals is not None))
    if sol is None or not getattr(sol, "found", False):
        return QPSolution(None, INFEASIBLE if sol is not None else FAILED,
                          f"{solver}: no solution found" if sol is not None
                          else f"{solver}: returned no result")
    return QPSolution(sol.x, SOLVED, "", float(getattr(sol, "solve_time", 0.0) or 0.0))


def solve_qp(P, q, G, h, lb, ub, solver: str, initvals=None) -> QPSolution:
    """``min 1/2 x^T P x + q^T x`` s.t. ``G x <= h``, ``lb <= x <= ub`` with ``solver``.

    Never raises: a backend exception or an unusable answer (None, wrong length, NaN/inf)
    becomes status ``"failed"`` with a one-line message.
    """
    return _guarded(solver, len(q), _backend, P, q, G, h, lb, ub, solver, initvals)


def solve_daqp_bounds(H, q, A, bupper, blower) -> QPSolution:
    """daqp on a problem already in its own form (C-contiguous float64 ``H`` (n, n), ``q``
    (n,), ``A`` (m, n), ``bupper`` / ``blower`` (n + m,): the first n entries bound x, the
    rest A x), as the compiled working-set assembly builds it. Never raises, like
    :func:`solve_qp`."""
    return _guarded("daqp", len(q), _daqp_raw, H, q, A, bupper, blower)


def _guarded(solver: str, n: int, fn, *args) -> QPSolution:
    """``fn(*args)`` with every exception and unusable answer turned into a failure."""
    try:
        sol = fn(*args)
    except Exception as exc:  # noqa: BLE001 - any backend crash becomes a reported failure
        interrupt = interrupt_of(exc)
        if interrupt is not None:  # a signal, not a solver failure
            raise interrupt from None
        return QPSolution(None, FAILED, f"{solver} raised {type(exc).__name__}: "
                          f"{' '.join(str(exc).split())[:200]}")
    if sol is None:  # qpsolvers' way of saying "no solution"
        return QPSolution(None, FAILED, f"{solver} returned no result")
    if not isinstance(sol, QPSolution):  # a bare solution vector
        sol = QPSolution(sol, SOLVED)
    if sol.status != SOLVED:
        return sol
    x = sol.x
    if not (type(x) is np.ndarray and x.dtype == np.float64 and x.ndim == 1):
        try:
            x = np.asarray(x, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return QPSolution(None, FAILED, f"{solver} returned a non-numeric solution")
    if x.shape != (n,):
        return QPSolution(None, FAILED, f"{solver} returned a solution of length {x.size}, "
                          f"expected {n}")
    if not np.isfinite(x).all():
        return QPSolution(None, FAILED, f"{solver} returned a non-finite solution")
    return sol if x is sol.x else QPSolution(x, SOLVED, "", sol.solve_time)
