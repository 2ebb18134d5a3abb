"""Stage 5 of the filter: the exact check of the predicted next state, :func:`verify_step`.

The barrier rows are linearised (the range and LOS ones only approximately in discrete time),
so the step is checked by exact geometry on the robots' *bodies* at the next state (the exact
dynamics, so unicycle bodies are checked where they really go): no robot pair newly closer than
r_safe, no robot newly within r_obs of a polygon, none newly outside the shrunk workspace, no
violation that the state already had made worse, and every enforced edge in range and (LOS
methods) occlusion-free. A failing step is halved up to ``max_backtracks`` times; if none
passes, zero velocity keeps the state, and with it every exact property, unchanged.
:func:`edge_failures` is the same edge test on its own (the ``fixed`` method uses it for edges
already broken at the call's state); :func:`check_state` at the call's state is also what
:mod:`.recovery` reads to see a state that is already unsafe.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .. import kernels as K
from ..geometry import GEOM_TOL
from .motion import RobotState
from .setup import FilterSetup

_NO_EDGES = np.zeros((0, 2), dtype=np.int64)
_SAFE: dict[tuple[int, float], StateCheck] = {}

__all__ = ["StateCheck", "Verification", "base_check", "check_state", "edge_failures",
           "verify_step"]


@dataclass(frozen=True)
class StateCheck:
    """Safety figures of the bodies at one state.

    :ivar pairs: robot pairs (P, 2) closer than r_safe, with their distances ``pair_dist``.
    :ivar obstacle_sd: signed distance (N,) of each body to the obstacles, capped at r_obs
        (negative inside); ``obstacle_sd < r_obs`` is a violation.
    :ivar wall_margin: (N,) smallest distance of each body to the shrunk workspace's sides
        (negative outside; ``inf`` without a workspace).
    :ivar edges: per enforced edge (T,): out of range / occluded.
    """

    pairs: np.ndarray
    pair_dist: np.ndarray
    obstacle_sd: np.ndarray
    wall_margin: np.ndarray
    edges: np.ndarray
    r_obs: float

    @classmethod
    def safe(cls, n: int, r_obs: float) -> StateCheck:
        """The figures of a state known to break no limit (the fast path's base); one
        read-only object per (n, r_obs), shared by every call."""
        out = _SAFE.get((n, r_obs))
        if out is None:
            arrays = (np.zeros((0, 2), dtype=np.int64), np.zeros(0), np.full(n, np.inf),
                      np.full(n, np.inf), np.zeros(0, dtype=bool))
            for a in arrays:
                a.setflags(write=False)
            out = _SAFE[(n, r_obs)] = cls(*arrays, r_obs)
            out.__dict__["unsafe"] = False  # known: skip the flatnonzero calls
        return out

    @cached_property
    def obstacle_robots(self) -> np.ndarray:
        return np.flatnonzero(self.obstacle_sd < self.r_obs - GEOM_TOL)

    @cached_property
    def wall_robots(self) -> np.ndarray:
        return np.flatnonzero(self.wall_margin < -GEOM_TOL)

    @cached_property
    def unsafe(self) -> bool:
        """Some body already breaks a safety limit."""
        return bool(len(self.pairs) or len(self.obstacle_robots) or len(self.wall_robots))

    def failures_since(self, base: StateCheck, tree: np.ndarray) -> np.ndarray:
        """Robots (sorted, unique) of every failure of this (next) state against ``base``: a
        violation ``base`` did not have, a violation of ``base`` that got worse (by more than
        the round-off tolerance), a broken enforced edge of ``tree``. Empty: the step is good."""
        out = [tree[self.edges].ravel()]
        if len(self.pairs):
            old, key = _pair_keys(base.pairs), _pair_keys(self.pairs)  # both ascending
            pos = np.searchsorted(old, key)
            known = pos < len(old)
            known[known] = old[pos[known]] == key[known]
            worse = ~known
            worse[known] = self.pair_dist[known] < base.pair_dist[pos[known]] - GEOM_TOL
            out.append(self.pairs[worse].ravel())
        limit = self.r_obs - GEOM_TOL
        bad = (self.obstacle_sd < limit) & ((base.obstacle_sd >= limit)
                                            | (self.obstacle_sd < base.obstacle_sd - GEOM_TOL))
        out.append(np.flatnonzero(bad))
        bad = (self.wall_margin < -GEOM_TOL) & ((base.wall_margin >= -GEOM_TOL)
                                                | (self.wall_margin < base.wall_margin
                                                   - GEOM_TOL))
        out.append(np.flatnonzero(bad))
        return np.unique(np.concatenate(out).astype(np.int64))


def _pair_keys(pairs: np.ndarray) -> np.ndarray:
    """One integer key per pair (P, 2) with i < j (ascending for pairs from check_state)."""
    return pairs[:, 0] * (1 << 32) + pairs[:, 1]


@dataclass(frozen=True)
class Verification:
    """Result of :func:`verify_step`: the verified ``step`` (N, 2), the ``halvings`` it took
    (``max_backtracks + 1`` when none passed), the enforced edges (F, 2) the full step would
    have broken, ``passed`` (some step was verified) and ``stopped``: robots (S,) held at zero
    velocity because no shortened step of theirs passed while the others' full step did."""

    step: np.ndarray
    halvings: int
    failed_edges: np.ndarray
    passed: bool
    stopped: np.ndarray


def edge_failures(bodies: np.ndarray, edges: np.ndarray, setup: FilterSetup) -> np.ndarray:
    """Bool (T,): enforced edge (T, 2) out of range, or (LOS methods) occluded, at ``bodies``."""
    if len(edges) == 0:
        return np.zeros(0, dtype=bool)
    xi, xj = bodies[edges[:, 0]], bodies[edges[:, 1]]
    bad = np.linalg.norm(xi - xj, axis=1) > setup.limits.r_comm + GEOM_TOL
    if setup.uses_los:
        bad |= setup.obstacles.segments_occluded(xi, xj)
    return bad


def base_check(bodies: np.ndarray, setup: FilterSetup) -> StateCheck:
    """:func:`check_state` at the call's state: one compiled pass says whether anything is
    broken (:func:`mlccst_env.kernels.violations`), and only then the full figures."""
    flags = K.violations(bodies, _NO_EDGES, setup.kernel_obstacles, setup.kernel_verify,
                         setup.inner is not None, False)
    if flags.any():
        return check_state(bodies, _NO_EDGES, setup)
    return StateCheck.safe(len(bodies), setup.limits.r_obs)


def check_state(bodies: np.ndarray, edges: np.ndarray, setup: FilterSetup) -> StateCheck:
    """Exact safety figures of ``bodies`` (N, 2) and the state of enforced ``edges`` (T, 2)."""
    lim = setup.limits
    pairs = K.pairs_within(bodies, lim.r_safe - GEOM_TOL)  # i < j, lexicographic
    dist = np.linalg.norm(bodies[pairs[:, 0]] - bodies[pairs[:, 1]], axis=1)
    n = len(bodies)
    if setup.obstacles.num_polygons:
        sd = setup.obstacles.signed_distance(bodies, cap=lim.r_obs)
    else:
        sd = np.full(n, lim.r_obs)
    if setup.inner is not None:
        lo, hi = setup.inner
        wall = np.minimum(bodies - lo, hi - bodies).min(axis=1)
    else:
        wall = np.full(n, np.inf)
    return StateCheck(pairs, dist, sd, wall, edge_failures(bodies, edges, setup), lim.r_obs)


def verify_step(state: RobotState, u: np.ndarray, tree: np.ndarray, setup: FilterSetup,
                base: StateCheck) -> Verification:
    """Check the step of u exactly (module docstring); halve u until it passes.

    ``base`` is :func:`check_state` at the call's state (no edges): only what it does not
    already have counts, and none of its violations may get worse. At the call's state every
    live tree edge is in range and clear (candidates are, broken fixed edges were dropped).
    """
    p, dt = setup.params, setup.limits.dt
    none = np.zeros(0, dtype=np.int64)
    if not base.unsafe:  # one compiled pass: the halving loop on the bodies' exact motion
        v = np.ascontiguousarray(state.body_velocity(u), dtype=np.float64)
        step_v, k, failed_mask = K.verify_step(
            state.bodies, v, np.ascontiguousarray(tree, dtype=np.int64).reshape(-1, 2),
            setup.kernel_obstacles, setup.kernel_verify, setup.inner is not None,
            setup.uses_los, dt, p.max_backtracks)
        if k <= p.max_backtracks:
            return Verification(u * 0.5**k, int(k), tree[failed_mask], True, none)
    step = u
    failed = tree[:0]
    culprits = none
    for k in range(p.max_backtracks + 1):
        nxt = check_state(state.next_bodies(step, setup.dynamics, dt), tree, setup)
        bad = nxt.failures_since(base, tree)
        if k == 0:
            failed = tree[nxt.edges]
            culprits = bad
        if len(bad) == 0:
            return Verification(step, k, failed, True, none)
        step = 0.5 * step
    # no shortened step passed: stop only the robots the failures involve (zero velocity
    # keeps their part of the state, and so every exact property of it), let the rest move
    stopped = culprits
    for _ in range(3):
        step = u.copy()
        step[stopped] = 0.0
        nxt = check_state(state.next_bodies(step, setup.dynamics, dt), tree, setup)
        bad = nxt.failures_since(base, tree)
        if len(bad) == 0:
            return Verification(step, p.max_backtracks + 1, failed, True, stopped)
        stopped = np.union1d(stopped, bad)
    return Verification(np.zeros_like(u), p.max_backtracks + 1, failed, False, none)
