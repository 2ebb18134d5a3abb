r"""Barrier rows of the filter's QP, vectorised, with exact pruning by the speed limit.

Every barrier h >= 0 gives one linear row ``dh/dt(u) + gamma h >= m`` on the joint control,
stored in the inequality form the QP uses,

.. math::  c_i^T u_i + c_j^T u_j \le b ,

as a :class:`Rows` table (one robot or two per row). The rows and their discrete-time margins m:

=================  ==============================  ============================================
row                h                               c_i, c_j, b
=================  ==============================  ============================================
robot-robot        |d|^2 - r_safe^2, d = x_i-x_j   -2d, 2d, gamma h
robot-obstacle     |x_i-x_o|^2 - r_o^2             -2(x_i-x_o), -, gamma h
wall (per axis)    x_ik - lo_k - r_wall (and hi)   -e_k (+e_k), -, gamma h
range              r_comm^2 - |d|^2                2d, -2d, gamma h - dt (2 u_max)^2
LOS (edge, o)      s^T Q s - 1                     -dh/dx_i, -dh/dx_j, gamma h - m_los
=================  ==============================  ============================================

Discrete time (x+ = x + dt u): the first three barriers are convex in x, so
``h(x+) >= h(x) + dt dh/dt(u) >= (1 - gamma dt) h(x)``: with ``gamma dt <= 1`` (enforced by
:class:`ShieldParams`) the rows hold exactly at every simulated step. The range barrier is
concave; its O(dt^2) remainder ``-dt^2 |u_i-u_j|^2 >= -dt^2 (2 u_max)^2`` is covered by the
constant margin. The LOS margin ``m_los = los_margin (dt 2 u_max / delta_ij)^2`` covers the
curvature of h_los along the step; the filter also verifies the next state exactly.

Unicycle bodies (:func:`body_rows`): a body moves by exactly ``c+ = c + dt (u . h) h`` with the
heading h (``world.dynamics``), so a row written on the body positions with coefficients c for
the body velocity becomes, in u, ``(h h^T c_i) . u_i + (h h^T c_j) . u_j <= b``, and the convex
rows stay exact in discrete time. Bodies move no faster than the points, so the pruning radii
hold as they are.

The rows are built by one compiled kernel, :func:`mlccst_env.kernels.barrier_rows` (its numpy
oracle, a builder per row kind, is in ``tests/oracles.py``).

Pruning: a row is implied by the speed limit when ``max_{u in U} c_i^T u_i + c_j^T u_j <= b``
(support function of U), and is dropped: the feasible set, hence the QP's solution, does not
change. The neighbour searches use radii outside of which every row is provably implied, so
far pairs and far obstacle samples are never built:

- robot pairs: ``|d| < (4u + sqrt(16u^2 + 4 gamma^2 r^2)) / (2 gamma)``;
- robot-obstacle: ``|d| < (2u + sqrt(4u^2 + 4 gamma^2 r^2)) / (2 gamma)``;
- LOS: with rho^2 = (2a/L)^2 + (b/delta)^2 the normalised radius of the sample,
  the row can only be active when ``(gamma - K) rho^2 - C rho - (gamma + m) < 0`` with
  ``C = 2u max(2/L, 1/delta)`` and ``K = 0`` ("paper") or ``2u (2/L + 1/(2 delta) + 2 delta/L^2)``
  ("exact"); the physical search radius around the edge midpoint is ``rho* max(L/2, delta)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import _kernels
from .speed import SpeedSet

__all__ = ["HARD_KINDS", "KIND_NAMES", "Rows", "body_rows", "build_rows"]

SAFETY, OBSTACLE, WALL, RANGE, LOS, RECOVERY = 0, 1, 2, 3, 4, 5
KIND_NAMES = ("safety", "obstacle", "wall", "range", "los", "recovery")
#: rows kept hard in the relaxed fallback QP (recovery rows, for states that are already
#: unsafe, are soft there: see ``shield.recovery``)
HARD_KINDS = (SAFETY, OBSTACLE, WALL)
_NO_VERTS = np.zeros((1, 2))  # no speed set: the body map without pruning


@dataclass(frozen=True)
class Rows:
    """Inequality rows ``ci . u_i + cj . u_j <= b``; ``j == -1`` marks single-robot rows.

    Arrays: ``i``, ``j`` (R,) int; ``ci``, ``cj`` (R, 2); ``b`` (R,); ``kind`` (R,) int8 with
    codes in :data:`KIND_NAMES`; ``edge`` (R,) the index of the enforced edge (or -1).
    """

    i: np.ndarray
    ci: np.ndarray
    j: np.ndarray
    cj: np.ndarray
    b: np.ndarray
    kind: np.ndarray
    edge: np.ndarray

    @staticmethod
    def make(i, ci, j, cj, b, kind: int, edge=None) -> Rows:
        n = len(b)
        return Rows(
            np.asarray(i, dtype=np.int64),
            np.asarray(ci, dtype=float).reshape(n, 2),
            np.full(n, -1, dtype=np.int64) if j is None else np.asarray(j, dtype=np.int64),
            np.zeros((n, 2)) if cj is None else np.asarray(cj, dtype=float).reshape(n, 2),
            np.asarray(b, dtype=float),
            np.full(n, kind, dtype=np.int8),
            np.full(n, -1, dtype=np.int64) if edge is None else np.asarray(edge, dtype=np.int64),
        )

    @staticmethod
    def concat(parts: list[Rows]) -> Rows:
        if not parts:
            return Rows.make([], np.zeros((0, 2)), [], np.zeros((0, 2)), [], SAFETY)
        return Rows(*(np.concatenate([getattr(p, f) for p in parts]) for f in Rows._fields()))

    @staticmethod
    def _fields():
        return ("i", "ci", "j", "cj", "b", "kind", "edge")

    def __len__(self) -> int:
        return len(self.b)

    def select(self, mask) -> Rows:
        return Rows(*(getattr(self, f)[mask] for f in Rows._fields()))

    def implied(self, speed: SpeedSet) -> np.ndarray:
        """Bool (R,): the row holds for every u in the speed set (safe to drop)."""
        s = speed.support(self.ci) + np.where(self.j >= 0, speed.support(self.cj), 0.0)
        return s <= self.b

    def kernel_args(self) -> tuple:
        """``(i, ci, j, cj, b, kind, edge)`` as the compiled kernels take them."""
        c = np.ascontiguousarray
        return (c(self.i, dtype=np.int64), c(self.ci, dtype=np.float64),
                c(self.j, dtype=np.int64), c(self.cj, dtype=np.float64),
                c(self.b, dtype=np.float64), c(self.kind, dtype=np.int8),
                c(self.edge, dtype=np.int64))

    def residual(self, u: np.ndarray) -> np.ndarray:
        """``b - lhs`` at the joint control u (N, 2): >= 0 where the row holds."""
        lhs = np.einsum("rk,rk->r", self.ci, u[self.i])
        two = self.j >= 0
        lhs[two] += np.einsum("rk,rk->r", self.cj[two], u[self.j[two]])
        return self.b - lhs

    def counts(self) -> dict[str, int]:
        c = np.bincount(self.kind, minlength=len(KIND_NAMES))
        return dict(zip(KIND_NAMES, c.tolist(), strict=True))


def body_rows(rows: Rows, dirs: np.ndarray) -> Rows:
    """Rows on body positions, in terms of the controls u of unicycles with unit headings
    ``dirs`` (N, 2) (module docstring): ``c -> (c . h) h`` per robot; a row whose gradient is
    orthogonal to the headings does not constrain u and is dropped when u = 0 satisfies it
    (kept, it would be 0 <= b with b tightened below 0 by round-off). Compiled
    (:func:`mlccst_env.kernels.unicycle_rows`, which ``shield.rows`` calls with the rest of
    the unicycle rows' treatment)."""
    return Rows(*_kernels().unicycle_rows(*rows.kernel_args(), dirs, -1, -1, 0.0, False, 0.0,
                                          _NO_VERTS))


def build_rows(x, parts: list[Rows], speed: SpeedSet, prune: bool) -> tuple[Rows, int]:
    """Concatenate row tables and drop the implied ones when pruning; also return the count."""
    rows = Rows.concat(parts)
    total = len(rows)
    if prune and total:
        rows = rows.select(~rows.implied(speed))
    return rows, total
