"""The task distances every env step reads, compiled: :func:`task_distances`, and the
success regions' :func:`region_distances` (``_region_distances`` inside the compiled steps).

Oracles: :func:`mlccst_env.metrics.task_distances` (numpy: ``|‖x - site_g‖ - radius_g|``) and
:func:`mlccst_env.world.success.region_distances`, the same operations in the same order, so
the same bits (``tests/test_kernels_team.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT

__all__ = ["region_distances", "task_distances"]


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


@njit(**JIT)
def region_distances(x: np.ndarray, groups: np.ndarray, rsites: np.ndarray, rradii: np.ndarray,
                     rdiscs: np.ndarray) -> np.ndarray:
    """``world.success.region_distances`` (N,) of the points ``x`` (N, 2) to the regions
    ``(rsites, rradii, rdiscs)`` (``world.success.success_regions``): the env's per-state
    figure (its holds, ``in_region`` block and arrival rewards)."""
    return _region_distances(x, groups, rsites, rradii, rdiscs)


@njit(**HELPER)
def _region_distances(x, groups, rsites, rradii, rdiscs) -> np.ndarray:
    """``world.success.region_distances`` (N,) of the points ``x`` (N, 2): ``| |x - site| - r
    |`` for a circle, ``max(0, |x - site| - radius)`` where ``rdiscs[g]`` (a rendezvous
    subgroup's disc); numpy's operations, so the same bits."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        g = groups[i]
        dx, dy = x[i, 0] - rsites[g, 0], x[i, 1] - rsites[g, 1]
        r = math.sqrt(dx * dx + dy * dy)
        out[i] = max(r - rradii[g], 0.0) if rdiscs[g] else abs(r - rradii[g])
    return out

