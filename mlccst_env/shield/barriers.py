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
from scipy.spatial import cKDTree

from .ellipsoid import edge_frames, los_barrier
from .speed import SpeedSet

__all__ = ["HARD_KINDS", "KIND_NAMES", "Rows", "body_rows", "build_rows", "los_rows",
           "obstacle_rows", "range_rows", "safety_rows", "wall_rows"]

SAFETY, OBSTACLE, WALL, RANGE, LOS, RECOVERY = 0, 1, 2, 3, 4, 5
KIND_NAMES = ("safety", "obstacle", "wall", "range", "los", "recovery")
#: rows kept hard in the relaxed fallback QP (recovery rows, for states that are already
#: unsafe, are soft there: see ``shield.recovery``)
HARD_KINDS = (SAFETY, OBSTACLE, WALL)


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

    def residual(self, u: np.ndarray) -> np.ndarray:
        """``b - lhs`` at the joint control u (N, 2): >= 0 where the row holds."""
        lhs = np.einsum("rk,rk->r", self.ci, u[self.i])
        two = self.j >= 0
        lhs[two] += np.einsum("rk,rk->r", self.cj[two], u[self.j[two]])
        return self.b - lhs

    def counts(self) -> dict[str, int]:
        c = np.bincount(self.kind, minlength=len(KIND_NAMES))
        return dict(zip(KIND_NAMES, c.tolist(), strict=True))


# ---------------------------------------------------------------------- radii for pruning
def _pair_radius(u_max, gamma, r):
    return (4 * u_max + np.sqrt(16 * u_max**2 + 4 * gamma**2 * r**2)) / (2 * gamma)


def _point_radius(u_max, gamma, r):
    return (2 * u_max + np.sqrt(4 * u_max**2 + 4 * gamma**2 * r**2)) / (2 * gamma)


def los_search_radius(length, delta, u_max, gamma, margin, derivative):
    """Radius (E,) around each edge midpoint outside which every LOS row is implied."""
    L = np.maximum(length, 1e-9)
    C = 2 * u_max * np.maximum(2.0 / L, 1.0 / delta)
    K = 0.0 if derivative == "paper" else 2 * u_max * (2.0 / L + 0.5 / delta + 2 * delta / L**2)
    a = gamma - K
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = (C + np.sqrt(C**2 + 4 * a * (gamma + margin))) / (2 * a)
    rho = np.where(a > 0, rho, np.inf)
    return rho * np.maximum(0.5 * L, delta)


# ---------------------------------------------------------------------- row builders
def safety_rows(x, r_safe, gamma, u_max, prune: bool) -> Rows:
    """Robot-robot rows for every pair (pairs beyond the pruning radius never built)."""
    n = len(x)
    if prune:
        pairs = cKDTree(x).query_pairs(_pair_radius(u_max, gamma, r_safe), output_type="ndarray")
        pairs = pairs.reshape(-1, 2)
    else:
        pairs = np.stack(np.triu_indices(n, k=1), axis=1)
    i, j = pairs[:, 0], pairs[:, 1]
    d = x[i] - x[j]
    h = (d * d).sum(1) - r_safe**2
    return Rows.make(i, -2 * d, j, 2 * d, gamma * h, SAFETY)


def obstacle_rows(x, samples, r, gamma, u_max, prune: bool, sample_tree=None) -> Rows:
    """Robot-to-boundary-sample rows (only samples within the pruning radius when pruning)."""
    n, f = len(x), len(samples)
    if f == 0:
        return Rows.concat([])
    if prune:
        tree = sample_tree if sample_tree is not None else cKDTree(samples)
        m = cKDTree(x).sparse_distance_matrix(
            tree, _point_radius(u_max, gamma, r), output_type="ndarray"
        )
        i, o = m["i"].astype(np.int64), m["j"].astype(np.int64)
    else:
        i, o = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(f), indexing="ij"))
    d = x[i] - samples[o]
    h = (d * d).sum(1) - r**2
    return Rows.make(i, -2 * d, None, None, gamma * h, OBSTACLE)


def wall_rows(x, lo, hi, gamma) -> Rows:
    """Four rows per robot keeping it inside the box [lo, hi] (each (2,)): the workspace
    shrunk by ``r_wall`` (:func:`mlccst_env.world.inner_box`)."""
    n = len(x)
    i = np.repeat(np.arange(n), 4)
    eye = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    c = np.tile(eye, (n, 1))
    h = np.concatenate([x - lo, hi - x], axis=1).ravel()
    return Rows.make(i, c, None, None, gamma * h, WALL)


def range_rows(x, edges, r_comm, gamma, margin) -> Rows:
    """Range rows for enforced edges (E, 2)."""
    i, j = edges[:, 0], edges[:, 1]
    d = x[i] - x[j]
    h = r_comm**2 - (d * d).sum(1)
    return Rows.make(i, 2 * d, j, -2 * d, gamma * h - margin, RANGE, np.arange(len(edges)))


def los_rows(
    x, edges, delta_e, samples, gamma, u_max, margin_e, derivative, prune: bool, sample_tree=None
) -> Rows:
    """LOS rows for enforced edges (E, 2) with per-edge thickness ``delta_e`` (E,).

    ``margin_e`` (E,) is each edge's constant m_los. Rows for (edge, sample) pairs outside the
    edge's search radius are never built when pruning.
    """
    e_count, f = len(edges), len(samples)
    if e_count == 0 or f == 0:
        return Rows.concat([])
    xi, xj = x[edges[:, 0]], x[edges[:, 1]]
    p0, length, _, _ = edge_frames(xi, xj)
    if prune:
        radius = los_search_radius(length, delta_e, u_max, gamma, margin_e, derivative)
        tree = sample_tree if sample_tree is not None else cKDTree(samples)
        finite = np.isfinite(radius)
        r_max = float(radius[finite].max()) if np.any(finite) else 0.0
        m = cKDTree(p0).sparse_distance_matrix(tree, r_max, output_type="ndarray")
        e_idx, o = m["i"].astype(np.int64), m["j"].astype(np.int64)
        keep = m["v"] <= radius[e_idx]
        e_idx, o = e_idx[keep], o[keep]
        if not np.all(finite):  # edges with no finite radius see every sample
            fin = finite[e_idx]
            inf_e = np.flatnonzero(~finite)
            e_idx = np.concatenate([e_idx[fin], np.repeat(inf_e, f)])
            o = np.concatenate([o[fin], np.tile(np.arange(f), len(inf_e))])
    else:
        e_idx, o = (a.ravel() for a in np.meshgrid(np.arange(e_count), np.arange(f), indexing="ij"))
    h, gi, gj = los_barrier(samples[o], xi[e_idx], xj[e_idx], delta_e[e_idx], derivative)
    b = gamma * h - margin_e[e_idx]
    return Rows.make(edges[e_idx, 0], -gi, edges[e_idx, 1], -gj, b, LOS, e_idx)


def body_rows(rows: Rows, dirs: np.ndarray) -> Rows:
    """Rows on body positions, in terms of the controls u of unicycles with unit headings
    ``dirs`` (N, 2) (module docstring)."""
    hi = dirs[rows.i]
    ci_h = np.einsum("rk,rk->r", rows.ci, hi)
    two = rows.j >= 0
    hj = dirs[np.where(two, rows.j, 0)]
    cj_h = np.where(two, np.einsum("rk,rk->r", rows.cj, hj), 0.0)
    # a row whose gradient is orthogonal to the headings does not constrain u: drop it when
    # u = 0 satisfies it (kept, it would be 0 <= b with b tightened below 0 by round-off)
    before = np.sqrt((rows.ci**2).sum(1) + (rows.cj**2).sum(1))
    keep = (np.abs(ci_h) + np.abs(cj_h) > 1e-9 * before) | (rows.b < 0)
    return Rows(rows.i[keep], hi[keep] * ci_h[keep, None], rows.j[keep],
                hj[keep] * cj_h[keep, None], rows.b[keep], rows.kind[keep], rows.edge[keep])


def build_rows(x, parts: list[Rows], speed: SpeedSet, prune: bool) -> tuple[Rows, int]:
    """Concatenate row tables and drop the implied ones when pruning; also return the count."""
    rows = Rows.concat(parts)
    total = len(rows)
    if prune and total:
        rows = rows.select(~rows.implied(speed))
    return rows, total
