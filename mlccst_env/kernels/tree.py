"""The tree stage: edge weights and the subgroup-first spanning tree, compiled.

Oracles (``tests/oracles.py``): ``connectivity_weights`` + ``los_weights`` (the paper's w^d and
the closed-form mean of w^los over the boundary samples) and ``spanning_tree`` (the
lexicographic Kruskal order of ``mlccst_env.shield.tree``, run there through scipy's MST on
the edges' ranks). Here the order is two stable sorts (by descending weight, then by block)
and Kruskal runs with a union-find, which gives the same tree: an MST of distinct ranks is
unique.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._grid import HELPER, JIT

__all__ = ["spanning_tree", "tree_weights"]


@njit(**JIT)
def tree_weights(x: np.ndarray, v: np.ndarray, edges: np.ndarray, delta: np.ndarray,
                 r_comm: float, gamma: float, mean: np.ndarray, cov: np.ndarray,
                 los: bool) -> np.ndarray:
    """w (E,) of each candidate edge (E, 2) under the nominal velocities v (N, 2): w^d, plus
    w^los (the mean over the samples, from their ``mean`` (2,) and covariance (2, 2)) when
    ``los``. See ``mlccst_env.shield.tree``."""
    e_count = edges.shape[0]
    w = np.empty(e_count)
    for k in range(e_count):
        i, j = edges[k, 0], edges[k, 1]
        dx, dy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
        dv0, dv1 = v[i, 0] - v[j, 0], v[i, 1] - v[j, 1]
        w[k] = -2.0 * (dx * dv0 + dy * dv1) + gamma * (r_comm * r_comm - (dx * dx + dy * dy))
        if not los:
            continue
        # edge frame: e = (x_j - x_i) / L, n = (-e_y, e_x), midpoint p0
        ex, ey = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
        length = np.sqrt(ex * ex + ey * ey)
        inv = max(length, 1e-12)
        ex, ey = ex / inv, ey / inv
        nx, ny = -ey, ex
        m0 = mean[0] - 0.5 * (x[i, 0] + x[j, 0])
        m1 = mean[1] - 0.5 * (x[i, 1] + x[j, 1])
        inv_a2 = 4.0 / inv**2
        inv_b2 = 1.0 / delta[k] ** 2
        me, mn = m0 * ex + m1 * ey, m0 * nx + m1 * ny
        s0, s1 = v[i, 0] + v[j, 0], v[i, 1] + v[j, 1]
        se, sn = s0 * ex + s1 * ey, s0 * nx + s1 * ny
        tr = (inv_a2 * (ex * (cov[0, 0] * ex + cov[0, 1] * ey) + ey * (cov[1, 0] * ex
                                                                     + cov[1, 1] * ey))
              + inv_b2 * (nx * (cov[0, 0] * nx + cov[0, 1] * ny) + ny * (cov[1, 0] * nx
                                                                        + cov[1, 1] * ny)))
        mean_h = tr + inv_a2 * me * me + inv_b2 * mn * mn - 1.0
        w[k] += -(inv_a2 * me * se + inv_b2 * mn * sn) + gamma * mean_h
    return w


@njit(**JIT)
def spanning_tree(n: int, edges: np.ndarray, groups: np.ndarray, w: np.ndarray,
                  penalised: np.ndarray):
    """Subgroup-first maximum spanning tree (or forest): ``(tree (T, 2) int64 with rows sorted,
    index (T,) int64 of each tree edge in edges)``. Kruskal in the order intra-subgroup
    unpenalised, intra penalised, cross unpenalised, cross penalised, each block by
    descending weight (ties: edge order)."""
    e_count = edges.shape[0]
    out = np.empty((max(n - 1, 0), 2), dtype=np.int64)
    idx = np.empty(max(n - 1, 0), dtype=np.int64)
    if e_count == 0 or n < 2:
        return out[:0].copy(), idx[:0].copy()
    neg = np.empty(e_count)
    for k in range(e_count):
        neg[k] = -w[k]
    by_w = _stable_argsort(neg)
    # stable sort by block (4 values): a counting sort, = by_w[argsort(block, "mergesort")]
    block = np.empty(e_count, dtype=np.int64)
    fill = np.zeros(5, dtype=np.int64)
    for k in range(e_count):
        e = by_w[k]
        cross = groups[edges[e, 0]] != groups[edges[e, 1]]
        block[k] = 2 * np.int64(cross) + np.int64(penalised[e])
        fill[block[k] + 1] += 1
    for b in range(4):
        fill[b + 1] += fill[b]
    order = np.empty(e_count, dtype=np.int64)
    for k in range(e_count):
        order[fill[block[k]]] = by_w[k]
        fill[block[k]] += 1
    parent = np.empty(n, dtype=np.int64)
    for v in range(n):
        parent[v] = v
    count = 0
    for k in range(e_count):
        e = order[k]
        a, b = edges[e, 0], edges[e, 1]
        while parent[a] != a:  # find with path halving
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a == b:
            continue
        parent[max(a, b)] = min(a, b)
        i, j = edges[e, 0], edges[e, 1]
        out[count, 0], out[count, 1] = min(i, j), max(i, j)
        idx[count] = e
        count += 1
        if count == n - 1:
            break
    keys = np.empty(count)  # i n + j < 2^53: exact, and distinct (any sort gives one order)
    for t in range(count):
        keys[t] = out[t, 0] * n + out[t, 1]
    order = _stable_argsort(keys)
    tree = np.empty((count, 2), dtype=np.int64)
    index = np.empty(count, dtype=np.int64)
    for t in range(count):
        tree[t, 0], tree[t, 1] = out[order[t], 0], out[order[t], 1]
        index[t] = idx[order[t]]
    return tree, index


@njit(**HELPER)
def _stable_argsort(keys: np.ndarray) -> np.ndarray:
    """``np.argsort(keys, kind="mergesort")`` for float64 keys (NaNs last, numpy's order): a
    bottom-up merge sort. A stable sort's result is unique, so this is the same permutation;
    numba's own argsort compiles a generic sort per dtype (seconds of cold compile)."""
    n = keys.shape[0]
    idx = np.empty(n, dtype=np.int64)
    tmp = np.empty(n, dtype=np.int64)
    for t in range(n):
        idx[t] = t
    width = 1
    while width < n:
        lo = 0
        while lo < n:
            mid, hi = min(lo + width, n), min(lo + 2 * width, n)
            i, j, k = lo, mid, lo
            while i < mid and j < hi:
                a, b = keys[idx[j]], keys[idx[i]]
                if a < b or (b != b and a == a):  # right strictly first (lt_floats)
                    tmp[k] = idx[j]
                    j += 1
                else:
                    tmp[k] = idx[i]
                    i += 1
                k += 1
            while i < mid:
                tmp[k] = idx[i]
                i += 1
                k += 1
            while j < hi:
                tmp[k] = idx[j]
                j += 1
                k += 1
            lo = hi
        idx, tmp = tmp, idx
        width *= 2
    return idx
