"""States that are already unsafe: rows that steer back instead of making the QP infeasible.

The standalone filter is called from other simulators and real robots, so it can be handed a
state that already breaks a safety limit: robots closer than r_safe (even at the same point),
a robot inside an obstacle or nearer than r_obs, a robot outside the shrunk workspace. A
barrier row with ``h < 0`` asks for ``dh/dt >= -gamma h > 0``, often more than the speed limit
allows (and nothing at all when two robots coincide: the gradient is zero), so the QP would be
infeasible and every robot would stop. Instead (:func:`recovery_rows`):

- every hard row violated at u = 0 (``b < 0``) asks for recovery at a bounded rate: its
  right-hand side is raised to ``-recovery_speed * u_max * |c|`` (move out along the row's
  normal at that speed), and it becomes a ``recovery`` row, soft in the relaxed fallback, so the
  robots the violation does not involve always keep a feasible QP;
- two robots at the same point get a deterministic separating direction (their headings'
  difference for unicycles, else a golden-angle direction per robot index);
- a robot inside an obstacle, or outside but nearer than r_obs, drops its violated
  boundary-sample rows (inside, all of them: they would push it deeper; outside, a dozen rows
  each asking to leave its own sample at full rate can contradict each other) for one row
  away from the nearest boundary point (toward the nearest exit when inside).

Unicycle bodies move only along their headings, so after the body map (clamped in
:func:`mlccst_env.kernels.unicycle_rows`) a recovery row asks for that rate along the heading's
share of its direction only; the filter's sliding target turns the robot toward the direction
first.

The exact next-state check (:mod:`.verify`) accepts a step only if no violation gets worse and
no new one appears, so recovery never costs the robots that were safe.
"""

from __future__ import annotations

import numpy as np

from .barriers import HARD_KINDS, OBSTACLE, RECOVERY, SAFETY, Rows
from .motion import RobotState
from .setup import FilterSetup
from .verify import StateCheck

__all__ = ["COINCIDENT", "describe", "recovery_rows"]

COINCIDENT = 1e-9  # m: closer than this, a pair's own direction is not usable
_GOLDEN = np.pi * (3.0 - np.sqrt(5.0))


def recovery_rows(rows: Rows, state: RobotState, base: StateCheck,
                  setup: FilterSetup) -> Rows:
    """``rows`` (on the bodies, before the body transform) with violated hard rows turned into
    recovery rows (module docstring). Returns ``rows`` itself when nothing is violated."""
    negative = rows.b < 0
    if not base.unsafe and not negative.any():
        return rows  # the common case: nothing to recover from
    violated = (rows.kind <= max(HARD_KINDS)) & negative  # HARD_KINDS are the first codes
    near = base.obstacle_robots  # inside, or within r_obs of, an obstacle
    inside = np.flatnonzero(base.obstacle_sd < 0)
    if not violated.any() and len(near) == 0:
        return rows
    s = setup.params.recovery_speed * setup.limits.u_max
    ci, cj, b = rows.ci.copy(), rows.cj.copy(), rows.b.copy()
    kind = rows.kind.copy()
    # coincident pairs: the gradient vanishes, use a deterministic separating direction
    two = rows.j >= 0
    pair = violated & (rows.kind == SAFETY) & two
    if pair.any():
        d = state.bodies[rows.i[pair]] - state.bodies[rows.j[pair]]
        close = np.linalg.norm(d, axis=1) < COINCIDENT
        if close.any():
            idx = np.flatnonzero(pair)[close]
            dhat = _separating(rows.i[idx], rows.j[idx], state)
            ci[idx], cj[idx] = -dhat, dhat
            b[idx] = -np.inf  # leave at the recovery speed (clamped below)
    norm = np.sqrt((ci**2).sum(1) + (cj**2).sum(1))
    b[violated] = np.maximum(b[violated], -s * norm[violated])
    kind[violated] = RECOVERY
    obstacle = rows.kind == OBSTACLE
    drop = obstacle & (np.isin(rows.i, inside) | (np.isin(rows.i, near) & violated))
    keep = ~drop
    out = Rows(rows.i[keep], ci[keep], rows.j[keep], cj[keep], b[keep], kind[keep],
               rows.edge[keep])
    if len(near) == 0:
        return out
    away = _away_directions(state.bodies[near], base.obstacle_sd[near] < 0, setup)
    extra = Rows.make(near, -away, None, None, np.full(len(near), -s), RECOVERY)
    return Rows.concat([out, extra])


def _separating(i: np.ndarray, j: np.ndarray, state: RobotState) -> np.ndarray:
    """Unit directions (P, 2) along which robot i leaves robot j (deterministic)."""
    if state.dirs is not None:  # unicycles can only drive along their headings
        d = state.dirs[i] - state.dirs[j]
        same = np.linalg.norm(d, axis=1) < 1e-6
        d[same] = state.dirs[i[same]]
    else:
        ang_i, ang_j = _GOLDEN * i, _GOLDEN * j
        d = np.stack([np.cos(ang_i) - np.cos(ang_j), np.sin(ang_i) - np.sin(ang_j)], axis=1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _away_directions(x: np.ndarray, inside: np.ndarray, setup: FilterSetup) -> np.ndarray:
    """Unit directions (K, 2) away from the obstacles for points near them: from the nearest
    boundary point outward, or toward it for points ``inside`` (K,) an obstacle."""
    q = setup.obstacles.nearest_boundary_point(x)
    d = np.where(inside[:, None], q - x, x - q)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    flat = n[:, 0] < 1e-12  # on the boundary: leave away from the polygon's vertex mean
    if flat.any():
        centre = setup.obstacles.vertices.mean(0)
        d[flat] = x[flat] - centre
        n[flat] = np.maximum(np.linalg.norm(d[flat], axis=1, keepdims=True), 1e-12)
    return d / n


def describe(base: StateCheck) -> str:
    """One line naming the robots of an unsafe state (empty when safe)."""
    parts = []
    for (i, j), dist in zip(base.pairs[:5].tolist(), base.pair_dist[:5].tolist(), strict=True):
        parts.append(f"robots {i} and {j} {dist:.4f} m apart (< r_safe)")
    inside = np.flatnonzero(base.obstacle_sd < 0)
    if len(inside):
        parts.append(f"robot(s) {inside[:5].tolist()} inside an obstacle")
    near = np.setdiff1d(base.obstacle_robots, inside)
    if len(near):
        parts.append(f"robot(s) {near[:5].tolist()} within r_obs of an obstacle")
    if len(base.wall_robots):
        parts.append(f"robot(s) {base.wall_robots[:5].tolist()} outside the workspace")
    return "state already unsafe: " + "; ".join(parts) if parts else ""
