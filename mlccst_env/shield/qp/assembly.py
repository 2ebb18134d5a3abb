r"""Assembling the QP in qpsolvers' form from :class:`~mlccst_env.shield.barriers.Rows`.

.. math::
    \min_u \; \sum_i \|u_i - \hat u_i\|^2 \quad \text{s.t.}\quad
    c_{i,r}^T u_i + c_{j,r}^T u_j \le b_r \;\; \forall r, \qquad u_i \in U \;\; \forall i

``P = I`` (2N x 2N), ``q = -u_hat``, ``G u <= h`` (every row scaled to unit norm and tightened
by :data:`ROW_TIGHTENING`), ``lb <= u <= ub`` for the box, and the polygon's facets as rows
``normals[f] . u_r <= offset`` (:func:`facet_rows`, only the ones that matter; see
:mod:`.active_set`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..barriers import Rows
from ..speed import SpeedSet

__all__ = ["FEASIBILITY_TOL", "ROW_TIGHTENING", "facet_rows", "row_matrix", "row_rhs",
           "row_scale", "speed_rows", "stack", "violation"]

FEASIBILITY_TOL = 1e-7
# Every (unit-norm) row is tightened by this much before solving, so a solver that meets its
# own tolerance (~1e-9) never lands on the wrong side of the true row. u = 0 stays feasible
# while gamma h >= ROW_TIGHTENING |c|, i.e. until a robot is within ~1e-8 m of a limit.
ROW_TIGHTENING = 1e-7


def row_scale(rows: Rows) -> np.ndarray:
    """1 / |row| (R,): unit rows keep the solvers' infeasibility detection honest."""
    norm = np.sqrt((rows.ci**2).sum(1) + (rows.cj**2).sum(1))
    return 1.0 / np.maximum(norm, 1e-12)


def row_matrix(rows: Rows, n: int, sparse: bool):
    """G (R, 2N) of the rows, each scaled to unit norm (dense or CSC); see :func:`row_rhs`."""
    r = len(rows)
    scale = row_scale(rows)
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


def row_rhs(rows: Rows) -> np.ndarray:
    """Right-hand sides matching the unit-norm rows of :func:`row_matrix`."""
    return rows.b * row_scale(rows) - ROW_TIGHTENING


def speed_rows(n: int, speed: SpeedSet, sparse: bool):
    """All polygon speed rows (N * sides, 2N), h; or (None, None) for the box."""
    if speed.kind == "box":
        return None, None
    g = sp.kron(sp.identity(n, format="csc"), sp.csc_matrix(speed.normals), format="csc")
    h = np.full(n * speed.sides, speed.offset)
    return (g if sparse else g.toarray()), h


def facet_rows(robots: np.ndarray, facets: np.ndarray, n: int, speed: SpeedSet, sparse: bool):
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


def stack(blocks, sparse: bool):
    """Stack the non-None row blocks (dense or CSC)."""
    blocks = [b for b in blocks if b is not None]
    return sp.vstack(blocks, format="csc") if sparse else np.vstack(blocks)


def violation(u: np.ndarray, rows: Rows, speed: SpeedSet) -> float:
    """Largest violation of the rows and of the speed set at u (0 when all hold)."""
    worst = 0.0
    if len(rows):
        worst = max(worst, float(np.max(-rows.residual(u), initial=0.0)))
    box = speed.box
    if box is not None:
        worst = max(worst, float(np.max(np.abs(u) - box, initial=0.0)))
    else:
        worst = max(worst, float(np.max(u @ speed.normals.T - speed.offset, initial=0.0)))
    return worst
