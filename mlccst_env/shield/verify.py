"""Stage 5 of the filter: the exact check of the predicted next state, :func:`verify_step`.

The barrier rows are linearised (the range and LOS ones only approximately in discrete time),
so the step ``x + dt u`` is checked by exact geometry: no *new* robot pair closer than
r_safe, no robot within r_obs of a polygon, none outside the shrunk workspace, and every
enforced edge in range and (LOS methods) occlusion-free. A failing step is halved up to
``max_backtracks`` times; if none passes, zero velocity keeps the state, and with it every
exact property, unchanged. :func:`edge_failures` is the same edge test on its own (the
``fixed`` method uses it for edges already broken at the call's state).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import GEOM_TOL
from .setup import FilterSetup

__all__ = ["StateCheck", "Verification", "check_state", "edge_failures", "verify_step"]


@dataclass(frozen=True)
class StateCheck:
    """Violations at one state: a robot pair closer than r_safe (``collision``), a robot
    within r_obs of an obstacle (``obstacle``), outside the shrunk workspace (``wall``), and
    per enforced edge (T,) out of range / occluded (``edges``)."""

    collision: bool
    obstacle: bool
    wall: bool
    edges: np.ndarray

    def new_since(self, base: StateCheck) -> StateCheck:
        """The violations of this state that ``base`` did not already have (edges kept)."""
        return StateCheck(self.collision and not base.collision,
                          self.obstacle and not base.obstacle,
                          self.wall and not base.wall, self.edges)

    @property
    def any(self) -> bool:
        return bool(self.collision or self.obstacle or self.wall or self.edges.any())


@dataclass(frozen=True)
class Verification:
    """Result of :func:`verify_step`: the verified ``step`` (N, 2) (zero if none passed), the
    ``halvings`` it took (``max_backtracks + 1`` when none passed) and the enforced edges
    (F, 2) the full step would have broken."""

    step: np.ndarray
    halvings: int
    failed_edges: np.ndarray
    passed: bool


def edge_failures(x: np.ndarray, edges: np.ndarray, setup: FilterSetup) -> np.ndarray:
    """Bool (T,): enforced edge (T, 2) out of range, or (LOS methods) occluded, at x."""
    if len(edges) == 0:
        return np.zeros(0, dtype=bool)
    xi, xj = x[edges[:, 0]], x[edges[:, 1]]
    bad = np.linalg.norm(xi - xj, axis=1) > setup.limits.r_comm + GEOM_TOL
    if setup.uses_los:
        bad |= setup.obstacles.segments_occluded(xi, xj)
    return bad


def check_state(x: np.ndarray, edges: np.ndarray, setup: FilterSetup) -> StateCheck:
    """Exact violations at positions x (N, 2) for enforced ``edges`` (T, 2)."""
    lim = setup.limits
    close = cKDTree(x).query_pairs(lim.r_safe - GEOM_TOL, output_type="ndarray")
    obstacle = False
    if setup.obstacles.num_polygons:
        near = setup.obstacles.distance(x, cap=lim.r_obs) < lim.r_obs - GEOM_TOL
        obstacle = bool(np.any(near))
    wall = False
    if setup.inner is not None:
        lo, hi = setup.inner
        wall = bool(np.any((x < lo - GEOM_TOL) | (x > hi + GEOM_TOL)))
    return StateCheck(len(close) > 0, obstacle, wall, edge_failures(x, edges, setup))


def verify_step(x: np.ndarray, u: np.ndarray, tree: np.ndarray,
                setup: FilterSetup) -> Verification:
    """Check ``x + dt u`` exactly (module docstring); halve u until it passes.

    At x itself every live tree edge is in range and clear (candidates are, broken fixed
    edges were dropped), so only the safety flags can already be set there: only violations
    that x does not already have count.
    """
    p, dt = setup.params, setup.limits.dt
    base = check_state(x, tree[:0], setup)
    step = u
    failed = tree[:0]
    for k in range(p.max_backtracks + 1):
        bad = check_state(x + dt * step, tree, setup).new_since(base)
        if k == 0:
            failed = tree[bad.edges]
        if not bad.any:
            return Verification(step, k, failed, True)
        step = 0.5 * step
    return Verification(np.zeros_like(u), p.max_backtracks + 1, failed, False)
