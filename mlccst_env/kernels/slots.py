"""Task configurations, compiled: how far candidate slot layouts are from LOS connected.

Oracle (``tests/oracles.py``: :func:`configuration_scores`): ``graph.los_edges`` on each
candidate configuration, then ``scipy.sparse.csgraph.connected_components`` of the whole LOS
graph and of every subgroup's induced subgraph.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._grid import JIT, READ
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
    k = rows.shape[0]
    out = np.full(c_count, 2 * n, dtype=np.int64)
    buf = scratch(obs)
    r2 = r_link * r_link
    moved = np.zeros(n, dtype=np.bool_)
    for t in range(k):
        moved[rows[t]] = True
    # the pairs of robots no candidate moves are the same in every candidate: their
    # components once (a score is a count of components, whatever order the pairs join in)
    whole0, sub0 = np.arange(n), np.arange(n)
    comps0, sub_comps0 = n, n
    if n >= 2:
        grid = robot_grid(x, r_link)  # pairs within r_link from a cell list: O(n), not O(n^2)
        nbuf = np.empty(n, dtype=np.int64)
        for i in range(n):
            if moved[i]:
                continue
            for t in range(neighbours(x, grid, i, r2, nbuf)):
                j = nbuf[t]
                if moved[j] or occluded(x[i, 0], x[i, 1], x[j, 0], x[j, 1], obs, buf):
                    continue
                comps0, sub_comps0 = _join(whole0, sub0, groups, i, j, comps0, sub_comps0)
    present = 0  # subgroups with at least one robot
    seen = np.zeros(m, dtype=np.bool_)
    for i in range(n):
        if not seen[groups[i]]:
            seen[groups[i]] = True
            present += 1
    y = x.copy()
    whole = np.empty(n, dtype=np.int64)
    sub = np.empty(n, dtype=np.int64)
    for c in range(c_count):
        for t in range(k):
            y[rows[t], 0] = cands[c, t, 0]
            y[rows[t], 1] = cands[c, t, 1]
        whole[:] = whole0
        sub[:] = sub0
        comps, sub_comps = comps0, sub_comps0
        for t in range(k):  # every pair with a moved robot, once, as (lower, higher) index
            a = rows[t]
            for b in range(n):
                if b == a or (moved[b] and b < a):
                    continue
                i, j = min(a, b), max(a, b)
                dx, dy = y[i, 0] - y[j, 0], y[i, 1] - y[j, 1]
                if dx * dx + dy * dy > r2 \
                        or occluded(y[i, 0], y[i, 1], y[j, 0], y[j, 1], obs, buf):
                    continue
                comps, sub_comps = _join(whole, sub, groups, i, j, comps, sub_comps)
        out[c] = comps + sub_comps - present
        if out[c] <= stop:
            break
    return out


@njit(**READ)
def _join(whole, sub, groups, i, j, comps, sub_comps):
    """Join robots i and j in the team's union-find (and their subgroup's, if the same):
    the component counts after it."""
    a, b = _find(whole, i), _find(whole, j)
    if a != b:
        whole[max(a, b)] = min(a, b)
        comps -= 1
    if groups[i] == groups[j]:
        a, b = _find(sub, i), _find(sub, j)
        if a != b:
            sub[max(a, b)] = min(a, b)
            sub_comps -= 1
    return comps, sub_comps
