"""Task configurations, compiled: how far candidate slot layouts are from LOS connected.

Oracle (``tests/oracles.py``: :func:`configuration_scores`): ``graph.los_edges`` on each
candidate configuration, then ``scipy.sparse.csgraph.connected_components`` of the whole LOS
graph and of every subgroup's induced subgraph.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._grid import JIT
from .geometry import occluded, scratch
from .pairs import neighbours, robot_grid
from .team import _find

__all__ = ["configuration_scores"]


@njit(**JIT)
def configuration_scores(x: np.ndarray, rows: np.ndarray, cands: np.ndarray,
                         groups: np.ndarray, m: int, obs, r_link: float,
                         stop: int) -> np.ndarray:
    """Score (C,) int64 of each candidate configuration: ``x`` (N, 2) with its ``rows`` (k,)
    replaced by ``cands[c]`` (C, k, 2). The score is the number of connected components of
    the LOS graph (pairs within ``r_link``, segment not occluded) plus, for each of the ``m``
    subgroups, its induced subgraph's components minus one: 1 exactly when the
    configuration is LOS connected globally and within every subgroup.

    ``stop`` > 0: the candidates after the first one scoring ``stop`` or less are not
    scored (their score is ``2 n``, more than any score: at most n components plus n - 1
    surplus ones). With ``stop = 1``, the least score there is, ``argmin`` of the scores is
    the same as without it."""
    n = x.shape[0]
    c_count = cands.shape[0]
    out = np.full(c_count, 2 * n, dtype=np.int64)
    y = x.copy()
    buf = scratch(obs)
    r2 = r_link * r_link
    whole = np.empty(n, dtype=np.int64)
    sub = np.empty(n, dtype=np.int64)
    nbuf = np.empty(n, dtype=np.int64)
    for c in range(c_count):
        for t in range(rows.shape[0]):
            y[rows[t], 0] = cands[c, t, 0]
            y[rows[t], 1] = cands[c, t, 1]
        for i in range(n):
            whole[i] = i
            sub[i] = i
        comps = n
        sub_comps = n
        grid = robot_grid(y, r_link)  # pairs within r_link from a cell list: O(n), not O(n^2)
        for i in range(n):
            for t in range(neighbours(y, grid, i, r2, nbuf)):
                j = nbuf[t]
                if occluded(y[i, 0], y[i, 1], y[j, 0], y[j, 1], obs, buf):
                    continue
                a, b = _find(whole, i), _find(whole, j)
                if a != b:
                    whole[max(a, b)] = min(a, b)
                    comps -= 1
                if groups[i] == groups[j]:
                    a, b = _find(sub, i), _find(sub, j)
                    if a != b:
                        sub[max(a, b)] = min(a, b)
                        sub_comps -= 1
        present = 0  # subgroups with at least one robot
        seen = np.zeros(m, dtype=np.bool_)
        for i in range(n):
            if not seen[groups[i]]:
                seen[groups[i]] = True
                present += 1
        out[c] = comps + sub_comps - present
        if out[c] <= stop:
            break
    return out
