"""Start-state sampling, compiled: the greedy acceptance of candidate positions.

Oracle (``tests/oracles.py``): ``scenarios.sampling._draw``'s loop, which accepts each
candidate in turn when its distance (``np.linalg.norm``) to every robot placed so far is at
least ``min_dist``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import JIT

__all__ = ["greedy_accept"]


@njit(**JIT)
def greedy_accept(cand: np.ndarray, pool: np.ndarray, need: int,
                  min_dist: float) -> np.ndarray:
    """Indices (k,) int64, k <= ``need``, of the candidates (C, 2) accepted in order: each at
    least ``min_dist`` from every row of ``pool`` (P, 2) and from the candidates accepted
    before it; stops at ``need``."""
    out = np.empty(min(need, cand.shape[0]), dtype=np.int64)
    count = 0
    for c in range(cand.shape[0]):
        if count == need:
            break
        cx, cy = cand[c, 0], cand[c, 1]
        ok = True
        for p in range(pool.shape[0]):
            dx, dy = pool[p, 0] - cx, pool[p, 1] - cy
            if not math.sqrt(dx * dx + dy * dy) >= min_dist:
                ok = False
                break
        if ok:
            for t in range(count):
                a = out[t]
                dx, dy = cand[a, 0] - cx, cand[a, 1] - cy
                if not math.sqrt(dx * dx + dy * dy) >= min_dist:
                    ok = False
                    break
        if ok:
            out[count] = c
            count += 1
    return out[:count].copy()
