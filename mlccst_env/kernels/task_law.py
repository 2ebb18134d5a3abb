"""The plain controller's law in one compiled call: :func:`task_command`.

``agents.TaskPolicy.command`` (pull toward the next waypoint at full speed, or ``k_p`` times
the offset at the target; LOS consensus within rendezvous subgroups; saturation at
``u_max``) on arrays, in numpy's operation order (the consensus sums over the edges' first
robots, then over their second ones, as ``np.add.at`` does), so the same bits. Oracle:
``tests/oracles.py::task_command`` (the numpy law). The batched env's kernel writes the same
law into the scripted block (:func:`task_law` is the helper both use).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT

__all__ = ["task_command", "task_law"]


@njit(**HELPER)
def task_law(x, targets, wp, groups, rz, edges, k_p: float, k_c: float,
             u_max: float) -> np.ndarray:
    """The command (N, 2) m/s at positions ``x`` toward ``targets`` through waypoints ``wp``
    (N, 2); ``groups`` (N,), ``rz`` (M,) bool the rendezvous subgroups, ``edges`` (E, 2) the
    LOS graph."""
    n = x.shape[0]
    u = np.empty((n, 2))
    for i in range(n):
        w0, w1 = wp[i, 0] - x[i, 0], wp[i, 1] - x[i, 1]
        t0, t1 = targets[i, 0] - x[i, 0], targets[i, 1] - x[i, 1]
        a0, a1 = w0 - t0, w1 - t1
        if math.sqrt(a0 * a0 + a1 * a1) < 1e-9:
            u[i, 0], u[i, 1] = k_p * w0, k_p * w1
        else:
            d = max(math.sqrt(w0 * w0 + w1 * w1), 1e-12)
            u[i, 0], u[i, 1] = (u_max * w0) / d, (u_max * w1) / d
    ne = edges.shape[0]
    if ne > 0:
        cons = np.zeros((n, 2))
        for e in range(ne):
            i, j = edges[e, 0], edges[e, 1]
            if groups[i] == groups[j] and rz[groups[i]]:
                cons[i, 0] += x[j, 0] - x[i, 0]
                cons[i, 1] += x[j, 1] - x[i, 1]
        for e in range(ne):
            i, j = edges[e, 0], edges[e, 1]
            if groups[i] == groups[j] and rz[groups[i]]:
                cons[j, 0] += x[i, 0] - x[j, 0]
                cons[j, 1] += x[i, 1] - x[j, 1]
        for i in range(n):
            u[i, 0] = u[i, 0] + k_c * cons[i, 0]
            u[i, 1] = u[i, 1] + k_c * cons[i, 1]
    for i in range(n):
        f = min(1.0, u_max / max(math.sqrt(u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1]), 1e-300))
        u[i, 0] = u[i, 0] * f
        u[i, 1] = u[i, 1] * f
    return u


@njit(**JIT)
def task_command(x: np.ndarray, targets: np.ndarray, wp: np.ndarray, groups: np.ndarray,
                 rz: np.ndarray, edges: np.ndarray, k_p: float, k_c: float,
                 u_max: float) -> np.ndarray:
    """:func:`task_law` as one call (float64 C-contiguous arrays; ``groups`` int64, ``rz``
    bool, ``edges`` int64)."""
    return task_law(x, targets, wp, groups, rz, edges, k_p, k_c, u_max)
