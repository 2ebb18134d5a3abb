"""Stage 3 of the filter: every barrier row of the QP for one state and one enforced tree.

Safety (robot-robot), obstacle samples, walls, and for each enforced edge its range row and
(LOS methods) its LOS rows; built by :mod:`.barriers` (which has the maths table), on the robots'
bodies, turned into rows on the controls for unicycles (:func:`.barriers.body_rows`), with
violated rows of a state that is already unsafe turned into recovery rows (:mod:`.recovery`),
and pruned exactly by the speed set when ``params.prune``. With
``unicycle_rows="inflate"`` the safety, obstacle and wall rows are on the look-ahead points
instead, with radii grown by ``2 l`` / ``l`` (Robotarium's construction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import barriers as B
from .motion import RobotState
from .recovery import clamp_recovery, recovery_rows
from .setup import FilterSetup
from .verify import StateCheck

__all__ = ["Problem", "hold_connectivity", "los_margin", "problem_rows"]


@dataclass(frozen=True)
class Problem:
    """The rows of one QP: ``rows`` (on the controls u), ``total`` (rows of the unpruned
    problem) and, for unicycles with ``unicycle_rows="body"``, ``slide``: the same body rows
    before the body map, i.e. as if the bodies could move sideways (the filter steers toward
    that motion first, see :mod:`.filter`)."""

    rows: B.Rows
    total: int
    slide: B.Rows | None = None


def los_margin(delta: np.ndarray, setup: FilterSetup) -> np.ndarray:
    """Per-edge LOS margin (E,): the curvature term ``los_margin (dt 2 u_max / delta)^2``,
    capped at half of what zero velocity leaves at the nearest sample (``h >= 1 /
    clearance_fraction^2 - 1`` there), so u = 0 always satisfies the row."""
    p, lim = setup.params, setup.limits
    h_min = 1.0 / p.clearance_fraction**2 - 1.0
    return np.minimum(p.los_margin * (lim.dt * lim.pair_speed / delta) ** 2,
                      0.5 * p.gamma * h_min)


def _safety_parts(x: np.ndarray, setup: FilterSetup, grow: float) -> tuple[list[B.Rows], int]:
    """Robot-robot, obstacle and wall rows on positions x, every radius grown by ``grow``
    (per robot: pairs keep ``r_safe + 2 grow``)."""
    p, lim = setup.params, setup.limits
    n, f = len(x), len(setup.samples)
    u = lim.u_max
    parts = [B.safety_rows(x, lim.r_safe + 2 * grow, p.gamma, u, p.prune)]
    total = n * (n - 1) // 2
    if f:
        r = lim.r_obs_samples if grow == 0 else math.sqrt(
            (lim.r_obs + grow) ** 2 + (0.5 * lim.spacing) ** 2)
        parts.append(B.obstacle_rows(x, setup.samples, r, p.gamma, u, p.prune,
                                     setup.sample_tree))
        total += n * f
    if setup.inner is not None:
        lo, hi = setup.inner
        parts.append(B.wall_rows(x, lo + grow, hi - grow, p.gamma))
        total += 4 * n
    return parts, total


def problem_rows(state: RobotState, tree: np.ndarray, delta: np.ndarray, setup: FilterSetup,
                 base: StateCheck) -> Problem:
    """The rows of the QP (pruned when asked), see :class:`Problem`.

    :param state: the robots' points, headings and bodies.
    :param tree: enforced edges (T, 2) that are currently intact (broken ones get no row).
    :param delta: their ellipsoid thickness (T,).
    :param base: :func:`~mlccst_env.shield.verify.check_state` at this state (what is already
        unsafe).
    """
    p, lim = setup.params, setup.limits
    c = state.bodies
    f = len(setup.samples)
    if setup.inflate:
        point_parts, total = _safety_parts(state.points, setup,
                                           setup.dynamics.projection_distance)
        body_parts: list[B.Rows] = []
    else:
        body_parts, total = _safety_parts(c, setup, 0.0)
        point_parts = []
    if len(tree):
        body_parts.append(B.range_rows(c, tree, lim.r_comm, p.gamma, setup.range_margin))
        total += len(tree)
        if setup.uses_los and f:
            body_parts.append(B.los_rows(c, tree, delta, setup.samples, p.gamma,
                                         lim.u_max, los_margin(delta, setup),
                                         p.los_derivative, p.prune, setup.sample_tree))
            total += len(tree) * f
    rows = recovery_rows(B.Rows.concat(body_parts), state, base, setup)
    slide = None
    if state.dirs is not None:
        slide = rows if setup.params.unicycle_rows == "body" else None
        # unicycles: LOS rows held (a body moving only along its heading often cannot make a
        # sample leave a penalised edge's ellipsoid at rate gamma |h|); range rows too, but
        # only when the QP is infeasible otherwise (``filter``): measured, README
        rows = clamp_recovery(hold_connectivity(B.body_rows(rows, state.dirs), (B.LOS,)), setup)
    if point_parts:
        rows = B.Rows.concat([rows, recovery_rows(B.Rows.concat(point_parts), state,
                                                  base, setup)])
    rows, _ = B.build_rows(c, [rows], setup.speed, p.prune)
    if slide is not None:
        slide, _ = B.build_rows(c, [slide], setup.speed, p.prune)
    return Problem(rows, total, slide)


def hold_connectivity(rows: B.Rows, kinds: tuple[int, ...] = (B.RANGE, B.LOS),
                      rate: float = 0.0) -> B.Rows:
    """Connectivity rows of ``kinds`` that zero velocity violates (``b < 0``: an edge at the
    range limit with its margin, a sample inside a penalised edge's ellipsoid) asking for
    recovery at no more than ``rate`` along their unit normal (``b >= -rate |c|``; ``rate =
    0``: "no worse") instead of ``gamma |h|``, which may be more than the robots can do (a
    unicycle body moves only along its heading). The exact check of the next state keeps
    every enforced edge in range and clear regardless."""
    conn = np.isin(rows.kind, kinds) & (rows.b < 0)
    if not conn.any():
        return rows
    floor = -rate * np.sqrt((rows.ci**2).sum(1) + (rows.cj**2).sum(1))
    return B.Rows(rows.i, rows.ci, rows.j, rows.cj, np.where(conn, np.maximum(rows.b, floor),
                                                             rows.b), rows.kind, rows.edge)
