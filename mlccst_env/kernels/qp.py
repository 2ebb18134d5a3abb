"""The QP layer's small dense helpers, compiled: the speed set's projections, the rows'
residuals and the dense working-set problem handed to daqp.

Oracles (``tests/oracles.py`` / the package's numpy maths): ``SpeedSet.nearest`` (Euclidean
projection onto the box or the polygon), ``SpeedSet.project`` (radial scaling into it),
``Rows.residual`` scaled by ``1 / |row|`` (``qp.assembly.row_scale``: :func:`screen_rows`,
:func:`qp_check`), and the dense
``row_matrix`` / ``row_rhs`` / ``facet_rows`` assembly of ``qp.assembly``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._grid import JIT, READ

__all__ = ["dense_problem", "facet_update", "los_margins", "qp_check", "report_figures",
           "row_components", "screen_rows", "speed_excess", "speed_nearest",
           "speed_project"]


@njit(**JIT)
def speed_nearest(u: np.ndarray, box: float, verts: np.ndarray, normals: np.ndarray,
                  offset: float) -> np.ndarray:
    """Euclidean projection (N, 2) of each row of u onto the speed set: the box ``|u_k| <=
    box`` when ``box > 0``, else the polygon of ``verts`` (n, 2) / ``normals . u <= offset``."""
    n = u.shape[0]
    out = u.copy()
    if box > 0.0:
        for i in range(n):
            out[i, 0] = min(max(u[i, 0], -box), box)
            out[i, 1] = min(max(u[i, 1], -box), box)
        return out
    m = verts.shape[0]
    for i in range(n):
        worst = -np.inf
        for f in range(m):
            worst = max(worst, normals[f, 0] * u[i, 0] + normals[f, 1] * u[i, 1])
        if not worst > offset:
            continue
        best, bx, by = np.inf, 0.0, 0.0
        for f in range(m):  # nearest point on each facet [v_f, v_{f+1}]
            ax, ay = verts[f, 0], verts[f, 1]
            g = f + 1 if f + 1 < m else 0
            abx, aby = verts[g, 0] - ax, verts[g, 1] - ay
            t = ((u[i, 0] - ax) * abx + (u[i, 1] - ay) * aby) / (abx * abx + aby * aby)
            t = min(max(t, 0.0), 1.0)
            px, py = ax + t * abx, ay + t * aby
            d = (u[i, 0] - px) ** 2 + (u[i, 1] - py) ** 2
            if d < best:
                best, bx, by = d, px, py
        out[i, 0], out[i, 1] = bx, by
    return out


@njit(**JIT)
def speed_project(u: np.ndarray, box: float, normals: np.ndarray, offset: float) -> np.ndarray:
    """A point of the speed set for each row of u (N, 2): clipped to the box, or scaled back
    radially into the polygon."""
    n = u.shape[0]
    out = u.copy()
    for i in range(n):
        if box > 0.0:
            out[i, 0] = min(max(u[i, 0], -box), box)
            out[i, 1] = min(max(u[i, 1], -box), box)
            continue
        worst = -np.inf
        for f in range(normals.shape[0]):
            worst = max(worst, normals[f, 0] * u[i, 0] + normals[f, 1] * u[i, 1])
        if worst > offset:
            s = offset / max(worst, 1e-300)
            out[i, 0], out[i, 1] = u[i, 0] * s, u[i, 1] * s
    return out


@njit(**READ)
def _excess_one(u0: float, u1: float, box: float, normals: np.ndarray, offset: float) -> float:
    if box > 0.0:
        return max(abs(u0) - box, abs(u1) - box)
    worst = -np.inf
    for f in range(normals.shape[0]):
        worst = max(worst, normals[f, 0] * u0 + normals[f, 1] * u1 - offset)
    return worst


@njit(**JIT)
def speed_excess(u: np.ndarray, box: float, normals: np.ndarray, offset: float) -> float:
    """How far the farthest row of u (N, 2) is outside the speed set (0 when all are in)."""
    worst = 0.0
    for r in range(u.shape[0]):
        worst = max(worst, _excess_one(u[r, 0], u[r, 1], box, normals, offset))
    return worst


@njit(**READ)
def _residual(r, i, ci, j, cj, b, u) -> float:
    lhs = ci[r, 0] * u[i[r], 0] + ci[r, 1] * u[i[r], 1]
    norm = ci[r, 0] * ci[r, 0] + ci[r, 1] * ci[r, 1]
    if j[r] >= 0:
        lhs += cj[r, 0] * u[j[r], 0] + cj[r, 1] * u[j[r], 1]
        norm += cj[r, 0] * cj[r, 0] + cj[r, 1] * cj[r, 1]
    return (b[r] - lhs) / max(math.sqrt(norm), 1e-12)


@njit(**JIT)
def screen_rows(i: np.ndarray, ci: np.ndarray, j: np.ndarray, cj: np.ndarray, b: np.ndarray,
                u: np.ndarray, screen: float) -> np.ndarray:
    """Bool (R,): the rows whose normalised residual at u (:func:`row_residuals`) is below
    ``screen`` (the first working set)."""
    out = np.empty(b.shape[0], dtype=np.bool_)
    for r in range(b.shape[0]):
        out[r] = _residual(r, i, ci, j, cj, b, u) < screen
    return out


@njit(**JIT)
def qp_check(i: np.ndarray, ci: np.ndarray, j: np.ndarray, cj: np.ndarray, b: np.ndarray,
             u: np.ndarray, work: np.ndarray, tol: float, box: float, normals: np.ndarray,
             offset: float):
    """After a working-set solve: ``(new, violation)``: whether a row outside ``work`` is
    violated by more than ``tol`` (normalised), and the largest violation of any row or of
    the speed set at u. Adds the violated rows to ``work`` (in place)."""
    new = False
    worst = speed_excess(u, box, normals, offset)
    for r in range(b.shape[0]):
        res = _residual(r, i, ci, j, cj, b, u)
        worst = max(worst, -res)
        if res < -tol:
            if not work[r]:
                new = True
                work[r] = True
    return new, worst


@njit(**JIT)
def los_margins(delta: np.ndarray, weight: float, reach: float, cap: float) -> np.ndarray:
    """``min(weight (reach / delta)^2, cap)`` (E,): the LOS rows' curvature margin
    (``shield.rows.los_margin``, the same operations)."""
    out = np.empty(delta.shape[0])
    for e in range(delta.shape[0]):
        out[e] = min(weight * (reach / delta[e]) ** 2, cap)
    return out


@njit(**JIT)
def row_components(i: np.ndarray, j: np.ndarray, work: np.ndarray, n: int, batch: int):
    """The independent blocks of the working-set QP, packed into batches: robots linked by a
    working row (one that holds two robots) share a block, and with the separable objective
    ``|u - u_hat|^2`` and per-robot speed limits the blocks' QPs are independent. Consecutive
    blocks (ordered by their lowest robot) are packed into one batch while it holds at most
    ``batch`` robots (a bigger block is a batch of its own): one solver call per batch, so
    small blocks cost no call each and big ones never meet. Returns ``(robots (k,) int64 of
    the touched robots grouped by batch, ascending within one, start (C + 1,) int64 the
    batch boundaries in robots, local (n,) int64 each robot's index within its batch or -1,
    row_batch (R,) int64 each working row's batch or -1)``."""
    parent = np.arange(n)
    mark = np.zeros(n, dtype=np.bool_)
    for r in range(work.shape[0]):
        if not work[r]:
            continue
        a = i[r]
        mark[a] = True
        if j[r] >= 0:
            b = j[r]
            mark[b] = True
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            while parent[b] != b:
                parent[b] = parent[parent[b]]
                b = parent[b]
            if a != b:
                parent[max(a, b)] = min(a, b)
    block = np.full(n, -1, dtype=np.int64)
    count = 0
    root_block = np.full(n, -1, dtype=np.int64)
    for v in range(n):  # roots are the lowest robot of their block: blocks in that order
        if not mark[v]:
            continue
        a = v
        while parent[a] != a:
            a = parent[a]
        if root_block[a] < 0:
            root_block[a] = count
            count += 1
        block[v] = root_block[a]
    size = np.zeros(count, dtype=np.int64)
    for v in range(n):
        if block[v] >= 0:
            size[block[v]] += 1
    batch_of = np.empty(count, dtype=np.int64)
    batches, filled = 0, 0
    for c in range(count):
        if batches == 0 or filled + size[c] > batch:
            batches += 1
            filled = 0
        batch_of[c] = batches - 1
        filled += size[c]
    start = np.zeros(batches + 1, dtype=np.int64)
    for c in range(count):
        start[batch_of[c] + 1] += size[c]
    for b in range(batches):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    robots = np.empty(start[batches], dtype=np.int64)
    local = np.full(n, -1, dtype=np.int64)
    for v in range(n):
        if block[v] >= 0:
            b = batch_of[block[v]]
            robots[fill[b]] = v
            local[v] = fill[b] - start[b]
            fill[b] += 1
    row_batch = np.full(work.shape[0], -1, dtype=np.int64)
    for r in range(work.shape[0]):
        if work[r]:
            row_batch[r] = batch_of[block[i[r]]]
    return robots, start, local, row_batch


@njit(**JIT)
def dense_problem(i: np.ndarray, ci: np.ndarray, j: np.ndarray, cj: np.ndarray, b: np.ndarray,
                  work: np.ndarray, local: np.ndarray, k: int, fr: np.ndarray, ff: np.ndarray,
                  normals: np.ndarray, offset: float, bound: float, tighten: float):
    """The dense working-set QP's constraints for daqp on the k robots of ``local``:
    ``(A (m, 2k), bupper (2k + m,), blower (2k + m,))`` with the simple bounds
    ``|u| <= bound`` first, then every working row scaled to unit norm and tightened by
    ``tighten``, then the facet rows ``normals[ff] . u_fr <= offset`` (``fr`` local robot
    indices)."""
    m_rows = 0
    for r in range(work.shape[0]):
        if work[r]:
            m_rows += 1
    m = m_rows + fr.shape[0]
    nv = 2 * k
    A = np.zeros((m, nv))
    bu = np.empty(nv + m)
    bl = np.full(nv + m, -1e30)
    for v in range(nv):
        bu[v], bl[v] = bound, -bound
    t = 0
    for r in range(work.shape[0]):
        if not work[r]:
            continue
        norm = ci[r, 0] * ci[r, 0] + ci[r, 1] * ci[r, 1]
        if j[r] >= 0:
            norm += cj[r, 0] * cj[r, 0] + cj[r, 1] * cj[r, 1]
        s = 1.0 / max(math.sqrt(norm), 1e-12)
        a = local[i[r]]
        A[t, 2 * a] += ci[r, 0] * s
        A[t, 2 * a + 1] += ci[r, 1] * s
        if j[r] >= 0:
            c = local[j[r]]
            A[t, 2 * c] += cj[r, 0] * s
            A[t, 2 * c + 1] += cj[r, 1] * s
        bu[nv + t] = b[r] * s - tighten
        t += 1
    for q in range(fr.shape[0]):
        A[t, 2 * fr[q]] = normals[ff[q], 0]
        A[t, 2 * fr[q] + 1] = normals[ff[q], 1]
        bu[nv + t] = offset
        t += 1
    return A, bu, bl


@njit(**JIT)
def report_figures(u: np.ndarray, u_hat: np.ndarray, tree: np.ndarray, groups: np.ndarray,
                   sizes: np.ndarray, box: float, verts: np.ndarray, normals: np.ndarray,
                   offset: float):
    """The report's figures of one call: ``(|u_i - u_hat_i|^2 (N,), their mean, change (N,):
    each robot's largest component change of u beyond what the speed limit alone does to
    u_hat, spans (M,) bool: the tree's edges inside subgroup m number sizes[m] - 1)``. What the
    speed limit alone does is the filter's answer with no other row: the Euclidean projection
    onto the speed set (:func:`speed_nearest`), not the radial scaling of
    :func:`speed_project` (a full-speed command between two polygon vertices differs by up to
    3e-3 m/s, which counted every such step as corrected)."""
    n = u.shape[0]
    dev = np.empty(n)
    lim = speed_nearest(u_hat, box, verts, normals, offset)
    change = np.empty(n)
    total = 0.0
    for i in range(n):
        d0, d1 = u[i, 0] - u_hat[i, 0], u[i, 1] - u_hat[i, 1]
        dev[i] = d0 * d0 + d1 * d1
        total += dev[i]
        change[i] = max(abs(u[i, 0] - lim[i, 0]), abs(u[i, 1] - lim[i, 1]))
    m = sizes.shape[0]
    intra = np.zeros(m, dtype=np.int64)
    for e in range(tree.shape[0]):
        g = groups[tree[e, 0]]
        if g == groups[tree[e, 1]]:
            intra[g] += 1
    spans = np.empty(m, dtype=np.bool_)
    for g in range(m):
        spans[g] = intra[g] == sizes[g] - 1
    return dev, total / n if n else np.nan, change, spans


@njit(**JIT)
def facet_update(u: np.ndarray, fr: np.ndarray, ff: np.ndarray, normals: np.ndarray,
                 offset: float, spread: int, first: bool):
    """The polygon's facets for the working-set QP: ``(fr, ff, added)``.

    ``first``: for every robot with ``|u_r| >= offset`` the facet its direction points at and
    ``spread`` neighbours each side (``qp.active_set.nearest_facets``). Otherwise: to the
    pairs (``fr``, ``ff``) add, for every robot whose u violates a facet by more than 1e-10,
    those facets around its direction and its most violated facet; ``added`` says whether
    any pair is new.
    """
    sides = normals.shape[0]
    n = u.shape[0]
    have = np.zeros((n, sides), dtype=np.bool_)
    for q in range(fr.shape[0]):
        have[fr[q], ff[q]] = True
    # at most one pair per (robot, facet) beyond the given ones (``have``): preallocated, a
    # typed list costs more compile time than it saves
    out_r = np.empty(fr.shape[0] + n * sides, dtype=np.int64)
    out_f = np.empty(out_r.shape[0], dtype=np.int64)
    count = fr.shape[0]
    for q in range(count):
        out_r[q], out_f[q] = fr[q], ff[q]
    added = False
    width = 2.0 * np.pi / sides
    for r in range(n):
        if first:
            if not math.sqrt(u[r, 0] ** 2 + u[r, 1] ** 2) >= offset:
                continue
        else:
            worst, wf = -np.inf, 0
            for f in range(sides):
                s = normals[f, 0] * u[r, 0] + normals[f, 1] * u[r, 1]
                if s > worst:
                    worst, wf = s, f
            if not worst - offset > 1e-10:
                continue
            if not have[r, wf]:
                have[r, wf] = True
                out_r[count], out_f[count] = r, wf
                count += 1
                added = True
        centre = int(math.floor(math.atan2(u[r, 1], u[r, 0]) / width))
        for o in range(-spread, spread + 1):
            f = (centre + o) % sides
            if not have[r, f]:
                have[r, f] = True
                out_r[count], out_f[count] = r, f
                count += 1
                added = True
    return out_r[:count].copy(), out_f[:count].copy(), added
