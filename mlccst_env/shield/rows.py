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

from .. import kernels as K
from . import barriers as B
from .motion import RobotState
from .recovery import recovery_rows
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


def los_margin_args(setup: FilterSetup) -> tuple[float, float, float]:
    """``(weight, reach, cap)`` of :func:`mlccst_env.kernels.los_margins` (see
    :func:`los_margin`), computed once here for the Python path and the compiled one."""
    p, lim = setup.params, setup.limits
    h_min = 1.0 / p.clearance_fraction**2 - 1.0
    return float(p.los_margin), float(lim.dt * lim.pair_speed), float(0.5 * p.gamma * h_min)


def los_margin(delta: np.ndarray, setup: FilterSetup) -> np.ndarray:
    """Per-edge LOS margin (E,): the curvature term ``los_margin (dt 2 u_max / delta)^2``,
    capped at half of what zero velocity leaves at the nearest sample (``h >= 1 /
    clearance_fraction^2 - 1`` there), so u = 0 always satisfies the row."""
    return K.los_margins(np.ascontiguousarray(delta, dtype=np.float64), *los_margin_args(setup))


def _kernel_rows(x: np.ndarray, tree: np.ndarray, delta: np.ndarray, setup: FilterSetup,
                 rp: np.ndarray | None = None) -> B.Rows:
    """Every barrier row on positions x (safety, obstacle samples, walls; range and LOS for
    ``tree``), pruned, in one compiled pass (:func:`mlccst_env.kernels.barrier_rows`)."""
    p = setup.params
    box, verts = setup.kernel_speed
    los = setup.uses_los and setup.has_samples and len(tree) > 0
    tree = np.ascontiguousarray(tree, dtype=np.int64).reshape(-1, 2)
    delta = np.ascontiguousarray(delta, dtype=np.float64)
    margin = los_margin(delta, setup) if los else delta
    i, ci, j, cj, b, kind, edge, _ = K.barrier_rows(
        x, tree, delta, margin, setup.kernel_samples,
        setup.kernel_rows if rp is None else rp, box, verts, setup.inner is not None, los,
        p.los_derivative == "exact", p.prune)
    return B.Rows(i, ci, j, cj, b, kind, edge)


def _grown_rows(setup: FilterSetup) -> np.ndarray:
    """Row parameters with Robotarium's radii (``unicycle_rows="inflate"``): pairs
    ``r_safe + 2 l``, samples ``sqrt((r_obs + l)^2 + (spacing / 2)^2)``, walls ``r_wall + l``."""
    lim, grow = setup.limits, setup.dynamics.projection_distance
    rp = setup.kernel_rows.copy()
    rp[0] = lim.r_safe + 2 * grow
    rp[1] = math.sqrt((lim.r_obs + grow) ** 2 + (0.5 * lim.spacing) ** 2)
    rp[6] = lim.r_wall + grow
    return rp


def problem_rows(state: RobotState, tree: np.ndarray, delta: np.ndarray, setup: FilterSetup,
                 base: StateCheck) -> Problem:
    """The rows of the QP (pruned when asked), see :class:`Problem`.

    :param state: the robots' points, headings and bodies.
    :param tree: enforced edges (T, 2) that are currently intact (broken ones get no row).
    :param delta: their ellipsoid thickness (T,).
    :param base: :func:`~mlccst_env.shield.verify.check_state` at this state (what is already
        unsafe).
    """
    p = setup.params
    c = state.bodies
    n, f = len(c), len(setup.samples)
    total = n * (n - 1) // 2 + n * f + (4 * n if setup.inner is not None else 0) + len(tree)
    if setup.uses_los and f:
        total += len(tree) * f
    rows = recovery_rows(_kernel_rows(c, tree, delta, setup), state, base, setup)
    slide = None
    if state.dirs is not None:
        slide = rows if p.unicycle_rows == "body" else None
        # unicycles, in one compiled call (kernels.unicycle_rows, the fast path's own): the
        # body map; LOS rows held at rate 0 (a body moving only along its heading often
        # cannot make a sample leave a penalised edge's ellipsoid at rate gamma |h|); range
        # rows too, but only when the QP is infeasible otherwise (``filter``): measured,
        # README; recovery rows asking for at most the recovery speed along their (now
        # shorter) coefficient vector; then the implied rows dropped
        box, verts = setup.kernel_speed
        rows = B.Rows(*K.unicycle_rows(
            *rows.kernel_args(), state.dirs, B.LOS, B.RECOVERY,
            p.recovery_speed * setup.limits.u_max, p.prune and not setup.inflate, box, verts))
        if setup.inflate:  # plus the point rows with grown radii (the body ones are implied)
            points = _kernel_rows(state.points, tree[:0], delta[:0], setup, _grown_rows(setup))
            rows = B.Rows.concat([rows, recovery_rows(points, state, base, setup)])
            rows, _ = B.build_rows(c, [rows], setup.speed, p.prune)
    elif base.unsafe:  # recovery raised some right-hand sides: drop what became implied
        rows, _ = B.build_rows(c, [rows], setup.speed, p.prune)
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
