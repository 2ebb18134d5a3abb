"""Stage 3 of the filter: every barrier row of the QP for one state and one enforced tree.

Safety (robot-robot), obstacle samples, walls, and for each enforced edge its range row and
(LOS methods) its LOS rows; built by :mod:`.barriers` (which has the maths table) and pruned
exactly by the speed set when ``params.prune``.
"""

from __future__ import annotations

import numpy as np

from . import barriers as B
from .setup import FilterSetup

__all__ = ["los_margin", "problem_rows"]


def los_margin(delta: np.ndarray, setup: FilterSetup) -> np.ndarray:
    """Per-edge LOS margin (E,): the curvature term ``los_margin (dt 2 u_max / delta)^2``,
    capped at half of what u = 0 leaves at the nearest sample (``h >= 1 / clearance_fraction^2
    - 1`` there), so u = 0 always satisfies the row."""
    p, lim = setup.params, setup.limits
    h_min = 1.0 / p.clearance_fraction**2 - 1.0
    return np.minimum(p.los_margin * (lim.dt * lim.pair_speed / delta) ** 2,
                      0.5 * p.gamma * h_min)




def problem_rows(x: np.ndarray, tree: np.ndarray, delta: np.ndarray,
                 setup: FilterSetup) -> tuple[B.Rows, int]:
    """Rows (pruned when asked) and the row count of the unpruned problem.

    :param x: positions (N, 2).
    :param tree: enforced edges (T, 2) that are currently intact (broken ones get no row).
    :param delta: their ellipsoid thickness (T,).
    """
    p, lim = setup.params, setup.limits
    n, f = len(x), len(setup.samples)
    prune = p.prune
    parts = [B.safety_rows(x, lim.r_safe, p.gamma, lim.u_max, prune)]
    total = n * (n - 1) // 2
    if f:
        parts.append(B.obstacle_rows(x, setup.samples, lim.r_obs_samples, p.gamma, lim.u_max,
                                     prune, setup.sample_tree))
        total += n * f
    if setup.inner is not None:
        parts.append(B.wall_rows(x, *setup.inner, p.gamma))
        total += 4 * n
    if len(tree):
        parts.append(B.range_rows(x, tree, lim.r_comm, p.gamma, setup.range_margin))
        total += len(tree)
        if setup.uses_los and f:
            parts.append(B.los_rows(x, tree, delta, setup.samples, p.gamma, lim.u_max,
                                    los_margin(delta, setup), p.los_derivative, prune,
                                    setup.sample_tree))
            total += len(tree) * f
    rows, _ = B.build_rows(x, parts, setup.speed, prune)
    return rows, total
