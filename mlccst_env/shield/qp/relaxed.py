"""The fallback QP: :func:`solve_relaxed`, slack on the connectivity rows, safety hard.

One slack per connectivity row (range, LOS), ``G_c u - s <= h_c``, ``s >= 0``, with cost
``slack_weight * |s|^2``; the safety rows (robot-robot, obstacle, wall) stay hard. With the state
safe, u = 0 and a large s are feasible, so it always has a solution.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..barriers import HARD_KINDS, Rows
from ..speed import SpeedSet
from .assembly import FEASIBILITY_TOL, row_matrix, row_rhs, speed_rows, stack, violation
from .backends import SPARSE_NATIVE, resolve_solver, solve_qp
from .results import QPResult

__all__ = ["solve_relaxed"]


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
        extra = sp.cscrow_matrix((g.shape[0], cols)) if sparse else np.zeros((g.shape[0], cols))
        return sp.hstack([g, extra], format="csc") if sparse else np.hstack([g, extra])

    gs, hs = speed_rows(n, speed, sparse)
    g_soft = row_matrix(soft_rows, n, sparse)
    eye = -sp.identity(ns, format="csc") if sparse else -np.eye(ns)
    g_soft = sp.hstack([g_soft, eye], format="csc") if sparse else np.hstack([g_soft, eye])
    G = stack([pad(row_matrix(hard_rows, n, sparse), ns), g_soft, pad(gs, ns)], sparse)
    h = np.concatenate([row_rhs(hard_rows), row_rhs(soft_rows)] + ([hs] if hs is not None else []))
    lb = np.concatenate([np.full(2 * n, -np.inf), np.zeros(ns)])
    ub = np.full(nv, np.inf)
    box = speed.box
    if box is not None:
        lb[: 2 * n], ub[: 2 * n] = -box, box
    sol = solve_qp(P, q, G, h, lb, ub, solver, None)
    if sol.x is None:
        return QPResult.failed(sol.message, sol.solve_time, sol.status)
    u = sol.x[: 2 * n].reshape(n, 2)
    viol = violation(u, hard_rows, speed)
    return QPResult(u, viol <= FEASIBILITY_TOL, viol, sol.solve_time)
