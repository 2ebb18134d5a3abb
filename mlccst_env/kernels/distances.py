"""The task distances every env step reads, compiled: :func:`task_distances`.

Oracle: :func:`mlccst_env.metrics.task_distances` (numpy: ``|‖x - site_g‖ - radius_g|``), the
same operations in the same order, so the same bits (``tests/test_kernels_team.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import JIT

__all__ = ["task_distances"]


@njit(**JIT)
def task_distances(x: np.ndarray, groups: np.ndarray, sites: np.ndarray,
                   radii: np.ndarray) -> np.ndarray:
    """Distance (N,) of each point of ``x`` (N, 2) to its subgroup's task region: the site
    ``sites[g]`` (M, 2) for radius 0, else the circle of ``radii[g]`` (M,) around it."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        g = groups[i]
        dx, dy = x[i, 0] - sites[g, 0], x[i, 1] - sites[g, 1]
        out[i] = abs(math.sqrt(dx * dx + dy * dy) - radii[g])
    return out
