"""The escape controller's inner loops (``agents.escape``) in compiled code.

- :func:`relax_angles`: the kept slots' angle relaxation of ``agents.escape.nearest_slots``
  (neighbours closer than the gap pushed apart symmetrically, up to 200 sweeps), the same
  IEEE operations in the same order as its numpy form, so the same bits;
- :func:`breadth_first_parents`: each robot's breadth-first parent over a group's LOS graph
  from a virtual root joined to the leaders (``agents.escape.chain_parents``), visiting
  neighbours in ascending index as scipy's ``breadth_first_order`` on the canonical CSR
  graph does, so the same parents;
- :func:`chain_parents`: ``agents.escape.chain_parents`` (the search from the groups'
  leaders, the leader for a robot it does not reach), the one definition the escape
  controller and the batched env's controllers (``kernels.nominal``) call.

Oracles (``tests/test_escape.py``): the numpy loop and scipy's search they replaced.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._grid import HELPER, JIT

__all__ = ["breadth_first_parents", "chain_parents", "relax_angles"]


@njit(**JIT)
def relax_angles(a: np.ndarray, step: float, sweeps: int) -> np.ndarray:
    """Sorted angles ``a`` (n,) pushed apart until neighbours (the last one's next is the
    first plus 2 pi) are at least ``step`` apart, or ``sweeps`` sweeps: each sweep adds to
    every gap short of ``step`` half the shortfall (plus 1e-12) on both sides, at once."""
    n = a.shape[0]
    a = a.copy()
    short = np.empty(n)
    two_pi = 2 * np.pi
    for _ in range(sweeps):
        any_short = False
        for i in range(n):
            nxt = a[i + 1] if i < n - 1 else a[0] + two_pi
            s = max(step - (nxt - a[i]), 0.0)
            short[i] = s
            any_short = any_short or s != 0.0
        if not any_short:
            break
        last = 0.5 * short[n - 1] + 1e-12  # push of the last gap, rolled onto the first
        for i in range(n):
            push = 0.5 * short[i] + 1e-12
            before = last if i == 0 else 0.5 * short[i - 1] + 1e-12
            a[i] = a[i] - push + before
    return a


@njit(**HELPER)
def breadth_first_parents(n: int, edges: np.ndarray, groups: np.ndarray,
                          heads: np.ndarray) -> np.ndarray:
    """(n,) int64 breadth-first predecessors over the edges (E, 2) inside a group, searched
    from a virtual root ``n`` joined to ``heads`` (ascending); -1 for robots not reached,
    ``n`` for the heads themselves."""
    deg = np.zeros(n + 2, dtype=np.int64)
    for e in range(edges.shape[0]):
        i, j = edges[e, 0], edges[e, 1]
        if groups[i] == groups[j]:
            deg[i + 1] += 1
            deg[j + 1] += 1
    start = np.cumsum(deg)  # start[v]: the first slot of v's neighbours
    nbr = np.empty(start[n + 1], dtype=np.int64)
    fill = start[:n + 1].copy()
    for e in range(edges.shape[0]):
        i, j = edges[e, 0], edges[e, 1]
        if groups[i] == groups[j]:
            nbr[fill[i]] = j
            fill[i] += 1
            nbr[fill[j]] = i
            fill[j] += 1
    for v in range(n):  # ascending neighbours (the canonical CSR order); lists are short
        for p in range(start[v] + 1, start[v + 1]):
            w = nbr[p]
            q = p
            while q > start[v] and nbr[q - 1] > w:
                nbr[q] = nbr[q - 1]
                q -= 1
            nbr[q] = w
    pred = np.full(n, -1, dtype=np.int64)
    seen = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for h in heads:
        if not seen[h]:
            seen[h] = True
            pred[h] = n
            queue[tail] = h
            tail += 1
    head = 0
    while head < tail:
        v = queue[head]
        head += 1
        for p in range(start[v], start[v + 1]):
            w = nbr[p]
            if not seen[w]:
                seen[w] = True
                pred[w] = v
                queue[tail] = w
                tail += 1
    return pred


@njit(**JIT)
def chain_parents(edges: np.ndarray, groups: np.ndarray, leader: np.ndarray) -> np.ndarray:
    """(N,) int64 each robot's breadth-first parent toward its group's leader over the LOS
    ``edges`` (E, 2) int64 within the group (:func:`breadth_first_parents` from the distinct
    leaders, ascending); a leader, and a robot its leader does not reach, get the leader.
    ``groups``, ``leader`` (N,) int64."""
    n = groups.shape[0]
    is_head = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        is_head[leader[i]] = True
    pred = breadth_first_parents(n, edges, groups, np.flatnonzero(is_head).astype(np.int64))
    out = np.empty(n, dtype=np.int64)
    for i in range(n):
        out[i] = leader[i] if (pred[i] < 0 or pred[i] == n) else pred[i]
    return out

