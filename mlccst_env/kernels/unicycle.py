"""Unicycle bodies in compiled code: the dynamics, the body map and the rows on the bodies.

One definition of every unicycle figure, so the PettingZoo env, the filter's Python path, its
fast path and the batched env get the same bits: ``world.dynamics.Unicycle`` and
``shield.motion.RobotState`` call these kernels, and the compiled filter and advance call
their helpers. Oracles (``tests/test_unicycle_kernels.py``): the numpy formulas of
``world.dynamics`` (the module docstring there has the model) and ``shield.barriers``, to the
last bit where numpy's and libm's ``arcsin`` agree (they differ in the last bit on a few
percent of arguments; the kernels are the definition).

- :func:`heading_dirs`: unit headings ``(cos theta, sin theta)`` (N, 2);
- :func:`body_centers`, :func:`controlled_points`: ``p - l h`` and ``c + l h``;
- :func:`unicycle_velocities`, :func:`unicycle_step`: the single-integrator map and one step;
- :func:`body_velocity`: ``h h^T u``, the bodies' velocity under u;
- :func:`unicycle_rows`: barrier rows on body positions turned into rows on the controls
  (``shield.barriers.body_rows``), held, clamped and pruned as ``shield.rows.problem_rows``
  does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import HELPER, JIT
from .rows import support

__all__ = ["body_centers", "body_velocity", "controlled_points", "heading_dirs",
           "unicycle_rows", "unicycle_step", "unicycle_velocities"]

#: a row whose gradient is orthogonal to the headings is dropped below this share of its norm
ORTHOGONAL = 1e-9


@njit(**HELPER)
def _dirs(th):
    n = th.shape[0]
    h = np.empty((n, 2))
    for i in range(n):
        h[i, 0] = math.cos(th[i])
        h[i, 1] = math.sin(th[i])
    return h


@njit(**HELPER)
def offset(x, th, dist):
    """``x + dist h(theta)`` (N, 2)."""
    h = _dirs(th)
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i, 0] = x[i, 0] + dist * h[i, 0]
        out[i, 1] = x[i, 1] + dist * h[i, 1]
    return out


@njit(**HELPER)
def body_offset(x, th, l):
    """``x - l h(theta)`` (N, 2): :func:`offset` by ``-l`` (``x + (-l) h`` is ``x - l h`` to
    the last bit in IEEE arithmetic)."""
    return offset(x, th, -l)


@njit(**JIT)
def heading_dirs(th: np.ndarray) -> np.ndarray:
    """Unit headings ``(cos theta, sin theta)`` (N, 2) of headings ``th`` (N,)."""
    return _dirs(th)


@njit(**JIT)
def body_centers(x: np.ndarray, th: np.ndarray, l: float) -> np.ndarray:
    """Body centres ``x - l h`` (N, 2) of look-ahead points ``x`` (N, 2) at headings ``th``."""
    return body_offset(x, th, l)


@njit(**JIT)
def controlled_points(c: np.ndarray, th: np.ndarray, l: float) -> np.ndarray:
    """Look-ahead points ``c + l h`` (N, 2) of bodies ``c`` (N, 2) at headings ``th``."""
    return offset(c, th, l)


@njit(**HELPER)
def _velocities(th, u, dt, l, w_max):
    """``(v (N,), omega (N,), clipped count)``: ``v = u . h``, ``omega = dtheta / dt`` with
    ``dtheta = arcsin(clip(dt (u . n) / l, -1, 1))`` clipped to ``w_max dt``."""
    n = th.shape[0]
    v = np.empty(n)
    omega = np.empty(n)
    lim = w_max * dt
    clipped = 0
    for i in range(n):
        h0, h1 = math.cos(th[i]), math.sin(th[i])
        s = min(max(dt * (u[i, 0] * -h1 + u[i, 1] * h0) / l, -1.0), 1.0)
        dtheta = math.asin(s)
        if abs(dtheta) > lim:
            clipped += 1
        dtheta = min(max(dtheta, -lim), lim)
        v[i] = u[i, 0] * h0 + u[i, 1] * h1
        omega[i] = dtheta / dt
    return v, omega, clipped


@njit(**JIT)
def unicycle_velocities(th: np.ndarray, u: np.ndarray, dt: float, l: float, w_max: float):
    """``(v (N,), omega (N,), clipped)`` of commands ``u`` (N, 2) over one step ``dt``:
    ``world.dynamics.Unicycle.velocities`` (``clipped``: how many angular speeds hit
    ``w_max``)."""
    return _velocities(th, u, dt, l, w_max)


@njit(**HELPER)
def step_into(x, th, u, dt, l, w_max, x_out, th_out):
    """One step of the look-ahead points ``x`` (N, 2) at headings ``th`` under ``u``, into
    ``x_out``, ``th_out``; returns the clipped count (``Unicycle.step``)."""
    v, omega, clipped = _velocities(th, u, dt, l, w_max)
    two_pi = 2 * np.pi
    for i in range(x.shape[0]):
        h0, h1 = math.cos(th[i]), math.sin(th[i])
        c0 = x[i, 0] - l * h0 + dt * v[i] * h0
        c1 = x[i, 1] - l * h1 + dt * v[i] * h1
        t = np.mod(th[i] + dt * omega[i] + np.pi, two_pi) - np.pi
        th_out[i] = t
        x_out[i, 0] = c0 + l * math.cos(t)
        x_out[i, 1] = c1 + l * math.sin(t)
    return clipped


@njit(**JIT)
def unicycle_step(x: np.ndarray, th: np.ndarray, u: np.ndarray, dt: float, l: float,
                  w_max: float):
    """``(points (N, 2), headings (N,), clipped)`` after one step of ``u`` (N, 2) from look-ahead
    points ``x`` at headings ``th``: the body moves ``dt (u . h) h``, the heading turns
    ``dt omega`` (wrapped to [-pi, pi)), the point is ``l`` ahead of the body."""
    x_out = np.empty_like(x)
    th_out = np.empty_like(th)
    clipped = step_into(x, th, u, dt, l, w_max, x_out, th_out)
    return x_out, th_out, clipped


@njit(**HELPER)
def velocity_of(dirs, u):
    """``h h^T u`` (N, 2): the bodies' velocity under ``u`` at unit headings ``dirs``."""
    out = np.empty_like(u)
    for i in range(u.shape[0]):
        s = dirs[i, 0] * u[i, 0] + dirs[i, 1] * u[i, 1]
        out[i, 0] = dirs[i, 0] * s
        out[i, 1] = dirs[i, 1] * s
    return out


@njit(**JIT)
def body_velocity(dirs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``h h^T u`` (N, 2): the velocity the bodies get from ``u`` at unit headings ``dirs``."""
    return velocity_of(dirs, u)


@njit(**HELPER)
def rows_on_bodies(i, ci, j, cj, b, kind, edge, dirs):
    """``shield.barriers.body_rows``: rows ``c_i . u_i (+ c_j . u_j) <= b`` on body positions
    turned into rows on the controls, ``c_i -> (c_i . h_i) h_i``; a row whose gradient is
    orthogonal to the headings is dropped unless ``b < 0``."""
    r_count = b.shape[0]
    ci_h = np.empty(r_count)
    cj_h = np.empty(r_count)
    keep = np.empty(r_count, dtype=np.bool_)
    kept = 0
    for r in range(r_count):
        a = i[r]
        ci_h[r] = ci[r, 0] * dirs[a, 0] + ci[r, 1] * dirs[a, 1]
        q = j[r] if j[r] >= 0 else 0
        cj_h[r] = cj[r, 0] * dirs[q, 0] + cj[r, 1] * dirs[q, 1] if j[r] >= 0 else 0.0
        before = math.sqrt((ci[r, 0] * ci[r, 0] + ci[r, 1] * ci[r, 1])
                           + (cj[r, 0] * cj[r, 0] + cj[r, 1] * cj[r, 1]))
        keep[r] = abs(ci_h[r]) + abs(cj_h[r]) > ORTHOGONAL * before or b[r] < 0.0
        kept += 1 if keep[r] else 0
    oi = np.empty(kept, dtype=np.int64)
    oj = np.empty(kept, dtype=np.int64)
    oci = np.empty((kept, 2))
    ocj = np.empty((kept, 2))
    ob = np.empty(kept)
    okind = np.empty(kept, dtype=kind.dtype)
    oedge = np.empty(kept, dtype=edge.dtype)
    k = 0
    for r in range(r_count):
        if not keep[r]:
            continue
        a = i[r]
        q = j[r] if j[r] >= 0 else 0
        oi[k], oj[k] = a, j[r]
        oci[k, 0], oci[k, 1] = dirs[a, 0] * ci_h[r], dirs[a, 1] * ci_h[r]
        ocj[k, 0], ocj[k, 1] = dirs[q, 0] * cj_h[r], dirs[q, 1] * cj_h[r]
        ob[k], okind[k], oedge[k] = b[r], kind[r], edge[r]
        k += 1
    return oi, oci, oj, ocj, ob, okind, oedge


@njit(**HELPER)
def hold_and_clamp(ci, cj, b, kind, hold_kind, recovery_kind, recovery_rate):
    """In place on ``b``: rows of ``hold_kind`` that zero velocity violates ask for "no
    worse" (``shield.rows.hold_connectivity`` at rate 0), rows of ``recovery_kind`` for at
    most ``recovery_rate |c|`` (``shield.recovery.clamp_recovery``); -1 turns either off."""
    for r in range(b.shape[0]):
        if kind[r] == hold_kind and b[r] < 0.0:
            norm = math.sqrt((ci[r, 0] * ci[r, 0] + ci[r, 1] * ci[r, 1])
                             + (cj[r, 0] * cj[r, 0] + cj[r, 1] * cj[r, 1]))
            b[r] = max(b[r], -0.0 * norm)
        elif kind[r] == recovery_kind:
            norm = math.sqrt((ci[r, 0] * ci[r, 0] + ci[r, 1] * ci[r, 1])
                             + (cj[r, 0] * cj[r, 0] + cj[r, 1] * cj[r, 1]))
            b[r] = max(b[r], -recovery_rate * norm)


@njit(**HELPER)
def drop_implied(i, ci, j, cj, b, kind, edge, box, verts):
    """The rows not implied by the speed set (``shield.barriers.build_rows`` with
    ``prune``: ``support(c_i) + support(c_j) <= b`` dropped)."""
    r_count = b.shape[0]
    keep = np.empty(r_count, dtype=np.bool_)
    for r in range(r_count):
        s = support(ci[r, 0], ci[r, 1], box, verts)
        if j[r] >= 0:
            s = s + support(cj[r, 0], cj[r, 1], box, verts)
        keep[r] = not s <= b[r]
    return i[keep], ci[keep], j[keep], cj[keep], b[keep], kind[keep], edge[keep]


@njit(**HELPER)
def body_problem(i, ci, j, cj, b, kind, edge, dirs, hold_kind, recovery_kind, recovery_rate,
                 prune, box, verts):
    """:func:`unicycle_rows` (the filter's fast path calls this helper itself)."""
    i, ci, j, cj, b, kind, edge = rows_on_bodies(i, ci, j, cj, b, kind, edge, dirs)
    hold_and_clamp(ci, cj, b, kind, hold_kind, recovery_kind, recovery_rate)
    if prune:
        return drop_implied(i, ci, j, cj, b, kind, edge, box, verts)
    return i, ci, j, cj, b, kind, edge


@njit(**JIT)
def unicycle_rows(i: np.ndarray, ci: np.ndarray, j: np.ndarray, cj: np.ndarray,
                  b: np.ndarray, kind: np.ndarray, edge: np.ndarray, dirs: np.ndarray,
                  hold_kind: int, recovery_kind: int, recovery_rate: float, prune: bool,
                  box: float, verts: np.ndarray):
    """The row table ``(i, ci, j, cj, b, kind, edge)`` (``j = -1``: one robot) on body
    positions as the rows of unicycles with unit headings ``dirs`` (N, 2), as
    ``shield.rows.problem_rows`` takes them: :func:`rows_on_bodies`, then
    :func:`hold_and_clamp`, then (``prune``) :func:`drop_implied` for the speed set ``box``,
    ``verts`` (``kernels.rows.speed_args``)."""
    return body_problem(i, ci, j, cj, b, kind, edge, dirs, hold_kind, recovery_kind,
                        recovery_rate, prune, box, verts)
