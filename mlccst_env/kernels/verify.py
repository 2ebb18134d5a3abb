"""The exact next-state check of the filter, and its halving loop, in one kernel call.

Oracles (``tests/oracles.py``): ``LegacyFilter._violations`` (flags [collision, obstacle,
wall, edge_0, ...]) and ``LegacyFilter._verify`` (halve the step until no flag is newly
raised). The tests are the
oracle's, in its floating-point order:

- collision: some pair with ``dx*dx + dy*dy <= (r_safe - tol)^2`` (cKDTree.query_pairs);
- obstacle: some robot with ``Obstacles.distance(x, cap=r_obs) < r_obs - tol``;
- wall: some coordinate below ``lo + r_wall - tol`` or above ``hi - r_wall + tol``;
- edge (i, j): ``|x_i - x_j| > r_comm + tol``, or (``los``) the segment is occluded.

Scalars are packed once with :func:`verify_params`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT
from .geometry import distance_one, occluded, scratch
from .pairs import neighbours, robot_grid

__all__ = ["VERIFY_PARAMS", "verify_params", "verify_step", "violations"]

VERIFY_PARAMS = ("r_safe", "r_obs", "r_wall", "r_comm", "tol", "lo_x", "lo_y", "hi_x", "hi_y")


def verify_params(r_safe: float, r_obs: float, r_wall: float, r_comm: float,
                  tol: float = 1e-9, workspace=None) -> np.ndarray:
    """The scalars (9,) float64 of :func:`violations`, in :data:`VERIFY_PARAMS` order: ``tol``
    is ``filter.GEOM_TOL``, ``r_obs`` the exact obstacle radius (not the sample one),
    ``workspace`` the (2, 2) box [lo, hi] of the wall test (zeros when None: pass
    ``wall=False`` then)."""
    ws = np.zeros((2, 2)) if workspace is None else np.asarray(workspace, dtype=float)
    return np.array([r_safe, r_obs, r_wall, r_comm, tol,
                     ws[0, 0], ws[0, 1], ws[1, 0], ws[1, 1]], dtype=float)


@njit(**HELPER)
def _flags(x, tree, m, obs, vp, wall, los, out, buf, nbuf):
    """Fill ``out[:3 + m]`` with the flags at state x for the first ``m`` edges of tree."""
    r_safe, r_obs, r_wall, r_comm, tol = vp[0], vp[1], vp[2], vp[3], vp[4]
    n = x.shape[0]
    out[0] = False
    r = r_safe - tol
    if n >= 2 and r >= 0.0:
        grid = robot_grid(x, r)
        for i in range(n):
            if neighbours(x, grid, i, r * r, nbuf) > 0:
                out[0] = True
                break
    out[1] = False
    if obs[2].shape[0] > 1:
        for i in range(n):
            if distance_one(x[i, 0], x[i, 1], r_obs, obs, buf) < r_obs - tol:
                out[1] = True
                break
    out[2] = False
    if wall:
        lo0, lo1 = vp[5] + r_wall - tol, vp[6] + r_wall - tol
        hi0, hi1 = vp[7] - r_wall + tol, vp[8] - r_wall + tol
        for i in range(n):
            if x[i, 0] < lo0 or x[i, 1] < lo1 or x[i, 0] > hi0 or x[i, 1] > hi1:
                out[2] = True
                break
    for e in range(m):
        i, j = tree[e, 0], tree[e, 1]
        dx, dy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
        bad = math.sqrt(dx * dx + dy * dy) > r_comm + tol
        if los and not bad:
            bad = occluded(x[i, 0], x[i, 1], x[j, 0], x[j, 1], obs, buf)
        out[3 + e] = bad


@njit(**JIT)
def violations(x: np.ndarray, tree: np.ndarray, obs, vp: np.ndarray,
               wall: bool, los: bool) -> np.ndarray:
    """Flags (3 + T,) bool at state ``x`` (N, 2): [collision, obstacle, wall, then one per
    edge of ``tree`` (T, 2) int64: out of range or (``los``) occluded]; the wall flag only
    when ``wall``; ``vp`` from :func:`verify_params`. Oracle: ``LegacyFilter._violations``."""
    out = np.zeros(3 + tree.shape[0], dtype=np.bool_)
    _flags(x, tree, tree.shape[0], obs, vp, wall, los, out, scratch(obs),
           np.empty(x.shape[0], dtype=np.int64))
    return out


@njit(**JIT)
def verify_step(x: np.ndarray, u: np.ndarray, tree: np.ndarray, obs,
                vp: np.ndarray, wall: bool, los: bool, dt: float, max_backtracks: int):
    """``(step (N, 2), backtracks, failed (T,) bool)``: the first of u, u/2, u/4, ... whose next
    state ``x + dt step`` raises no flag that was not already raised at x (edges count as clear
    at x), the number of halvings, and the tree edges the full step breaks. After
    ``max_backtracks`` halvings the step is zero and backtracks = max_backtracks + 1.
    Oracle: ``LegacyFilter._verify``."""
    return verify_from(x, u, tree, obs, vp, wall, los, dt, max_backtracks, np.bool_(False))


@njit(**HELPER)
def verify_from(x, u, tree, obs, vp, wall, los, dt, max_backtracks, clear):
    """:func:`verify_step`; ``clear``: the caller knows x raises no flag (its
    :func:`violations` without edges were all False, which is what the flags at x are
    here: edges count as clear at x), so they are not computed again."""
    n, t_count = x.shape[0], tree.shape[0]
    buf = scratch(obs)
    nbuf = np.empty(n, dtype=np.int64)
    base = np.zeros(3 + t_count, dtype=np.bool_)
    if not clear:
        _flags(x, tree, np.int64(0), obs, vp, wall, los, base, buf, nbuf)
    flags = np.zeros(3 + t_count, dtype=np.bool_)
    failed = np.zeros(t_count, dtype=np.bool_)
    step = u.copy()
    nxt = np.empty((n, 2))
    for k in range(max_backtracks + 1):
        for i in range(n):
            nxt[i, 0] = x[i, 0] + dt * step[i, 0]
            nxt[i, 1] = x[i, 1] + dt * step[i, 1]
        _flags(nxt, tree, t_count, obs, vp, wall, los, flags, buf, nbuf)
        any_bad = False
        for c in range(3 + t_count):
            bad = flags[c] and not base[c]
            any_bad = any_bad or bad
            if k == 0 and c >= 3:
                failed[c - 3] = bad
        if not any_bad:
            return step, k, failed
        for i in range(n):
            step[i, 0] = 0.5 * step[i, 0]
            step[i, 1] = 0.5 * step[i, 1]
    return np.zeros((n, 2)), max_backtracks + 1, failed
