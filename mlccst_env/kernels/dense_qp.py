"""A compiled dense QP for the filter's working-set problems: the Euclidean projection
``min 1/2 |x|^2 + q^T x`` s.t. ``blower <= [x; A x] <= bupper`` (the Hessian is the identity:
the filter projects u_hat), in daqp's bound layout, so it takes what ``dense_problem`` builds.

Method: Goldfarb and Idnani's dual active set (Math. Programming 27, 1983) with H = I. It
starts at the unconstrained optimum ``x = -q``, adds the most violated constraint (normalised
by its row norm) and moves along the part of its normal orthogonal to the active normals,
dropping an active constraint whose multiplier would turn negative, until no constraint is
violated by more than ``tol``. Every iterate is dual feasible, so the first primal feasible
one is the optimum; a violated constraint that no step can reduce proves infeasibility.

Status codes: :data:`OPTIMAL` 1, :data:`INFEASIBLE` -1, :data:`ITERATION_LIMIT` 0 (also for
nearly dependent active normals). On anything but an optimum the caller falls back to daqp,
which also decides every infeasible case. Oracles: daqp and clarabel on random problems
(``tests/test_dense_qp.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._grid import JIT, READ

__all__ = ["INFEASIBLE", "ITERATION_LIMIT", "OPTIMAL", "projection_qp"]

OPTIMAL, INFEASIBLE, ITERATION_LIMIT = 1, -1, 0
_ABSENT = 1e29  # |bound| beyond this: no constraint (daqp's -1e30 convention)


@njit(**READ)
def _dot(cols: np.ndarray, vals: np.ndarray, lo: int, hi: int, x: np.ndarray) -> float:
    acc = 0.0
    for e in range(lo, hi):
        acc += vals[e] * x[cols[e]]
    return acc


@njit(**READ)
def _row_dot(cols, vals, ptr, a: int, b: int, scratch: np.ndarray) -> float:
    """c_a . c_b of two sparse rows (``scratch``: a zero vector of length n, left zero)."""
    for e in range(ptr[a], ptr[a + 1]):
        scratch[cols[e]] = vals[e]
    acc = _dot(cols, vals, ptr[b], ptr[b + 1], scratch)
    for e in range(ptr[a], ptr[a + 1]):
        scratch[cols[e]] = 0.0
    return acc


@njit(**JIT)
def projection_qp(q: np.ndarray, A: np.ndarray, bupper: np.ndarray, blower: np.ndarray,
                  tol: float, max_iter: int):
    """``(x (n,), status, iterations)`` of ``min 1/2 |x|^2 + q^T x`` s.t. ``blower[:n] <= x
    <= bupper[:n]`` and ``blower[n:] <= A x <= bupper[n:]`` (A (m, n), C-contiguous); bounds
    beyond 1e29 in magnitude are absent. ``tol``: largest normalised violation accepted.
    The rows are kept sparse (the filter's have two or four nonzeros), so one iteration costs
    the active set's size times the nonzeros, not the matrix."""
    n = q.shape[0]
    m = A.shape[0]
    nnz = 2 * n
    for row in range(m):
        for v in range(n):
            if A[row, v] != 0.0:
                nnz += 2
    # one-sided unit rows c^T x <= d in CSR (cols, vals, ptr)
    cols = np.empty(nnz, dtype=np.int64)
    vals = np.empty(nnz)
    ptr = np.zeros(2 * (n + m) + 1, dtype=np.int64)
    d = np.empty(2 * (n + m))
    nc, e = 0, 0
    for v in range(n):
        for side in range(2):
            bound = bupper[v] if side == 0 else -blower[v]
            if bound >= _ABSENT:
                continue
            cols[e], vals[e] = v, 1.0 if side == 0 else -1.0
            e += 1
            d[nc] = bound
            nc += 1
            ptr[nc] = e
    for row in range(m):
        norm = 0.0
        for v in range(n):
            norm += A[row, v] * A[row, v]
        norm = np.sqrt(norm)
        if norm < 1e-300:  # an empty row: feasible iff its bounds hold at 0
            if bupper[n + row] < -tol or blower[n + row] > tol:
                return -q.copy(), INFEASIBLE, 0
            continue
        for side in range(2):
            bound = bupper[n + row] if side == 0 else -blower[n + row]
            if bound >= _ABSENT:
                continue
            sign = 1.0 if side == 0 else -1.0
            for v in range(n):
                if A[row, v] != 0.0:
                    cols[e], vals[e] = v, sign * A[row, v] / norm
                    e += 1
            d[nc] = bound / norm
            nc += 1
            ptr[nc] = e
    x = -q.copy()
    lam = np.zeros(nc)
    active = np.empty(n, dtype=np.int64)  # at most n independent active normals
    gram = np.empty((n, n))               # gram[a, b] = c_active[a] . c_active[b]
    chol = np.empty((n, n))               # its Cholesky factor (lower)
    y = np.empty(n)
    w = np.empty(n)
    r = np.empty(n)
    z = np.empty(n)
    scratch = np.zeros(n)
    n_act = 0
    stale = False
    it = 0
    while it < max_iter:
        p, worst = np.int64(-1), tol  # the most violated constraint (typed: see _grid.JIT)
        for c in range(nc):
            s = _dot(cols, vals, ptr[c], ptr[c + 1], x) - d[c]
            if s > worst:
                p, worst = c, s
        if p < 0:
            return x, OPTIMAL, it
        for a in range(n_act):
            y[a] = _row_dot(cols, vals, ptr, p, active[a], scratch)
        while it < max_iter:  # add p, dropping blocking constraints on the way
            it += 1
            if stale:  # after a drop: refactor the Gram matrix (an add extends it below)
                for a in range(n_act):
                    for b in range(a + 1):
                        acc = gram[a, b]
                        for k in range(b):
                            acc -= chol[a, k] * chol[b, k]
                        if a == b:
                            if acc <= 1e-12:  # nearly dependent normals: leave it to daqp
                                return x, ITERATION_LIMIT, it
                            chol[a, a] = np.sqrt(acc)
                        else:
                            chol[a, b] = acc / chol[b, b]
                stale = False
            # r = (N^T N)^-1 N^T c_p, N = the active normals; w = L^-1 N^T c_p is kept: the
            # factor's new row if p is added
            for a in range(n_act):
                acc = y[a]
                for k in range(a):
                    acc -= chol[a, k] * w[k]
                w[a] = acc / chol[a, a]
            for a in range(n_act - 1, -1, -1):
                acc = w[a]
                for k in range(a + 1, n_act):
                    acc -= chol[k, a] * r[k]
                r[a] = acc / chol[a, a]
            # z = c_p - N r: the part of c_p orthogonal to the active normals
            for v in range(n):
                z[v] = 0.0
            for k in range(ptr[p], ptr[p + 1]):
                z[cols[k]] = vals[k]
            for a in range(n_act):
                c = active[a]
                for k in range(ptr[c], ptr[c + 1]):
                    z[cols[k]] -= r[a] * vals[k]
            zz = _dot(cols, vals, ptr[p], ptr[p + 1], z)
            s = _dot(cols, vals, ptr[p], ptr[p + 1], x) - d[p]
            # full step: p becomes active (not when the active normals already span R^n)
            t1 = s / zz if zz > 1e-10 and n_act < n else np.inf
            t2, block = np.inf, -1  # partial step: an active multiplier reaches 0
            for a in range(n_act):
                if r[a] > 1e-14:
                    ratio = lam[active[a]] / r[a]
                    if ratio < t2:
                        t2, block = ratio, a
            t = min(t1, t2)
            if t == np.inf:  # p cannot be reduced: inconsistent rows (or nearly so)
                return x, INFEASIBLE if zz <= 1e-20 else ITERATION_LIMIT, it
            if t1 < np.inf:
                for v in range(n):
                    x[v] -= t * z[v]
            for a in range(n_act):
                lam[active[a]] -= t * r[a]
            lam[p] += t
            if t1 <= t2:
                ww = 0.0
                for a in range(n_act):
                    gram[n_act, a] = gram[a, n_act] = y[a]
                    chol[n_act, a] = w[a]
                    ww += w[a] * w[a]
                gram[n_act, n_act] = 1.0  # unit rows
                if 1.0 - ww <= 1e-12:
                    return x, ITERATION_LIMIT, it
                chol[n_act, n_act] = np.sqrt(1.0 - ww)
                active[n_act] = p
                n_act += 1
                break
            lam[active[block]] = 0.0  # drop the blocking constraint
            for a in range(block, n_act - 1):
                active[a] = active[a + 1]
                y[a] = y[a + 1]
                for b in range(n_act):
                    gram[a, b] = gram[a + 1, b]
            for b in range(block, n_act - 1):
                for a in range(n_act - 1):
                    gram[a, b] = gram[a, b + 1]
            n_act -= 1
            stale = True
    return x, ITERATION_LIMIT, it
