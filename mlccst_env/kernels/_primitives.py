"""Scalar geometric primitives, written in the oracle's floating-point operation order.

Each function here is the scalar form of a broadcast numpy function in
``mlccst_env.geometry`` and evaluates the same IEEE operations in the same order (no fastmath,
no FMA contraction), so booleans agree bit-for-bit and distances to the last bit.
"""

from __future__ import annotations

import math

from numba import njit

from ._grid import READ

_EPS = 1e-12  # geometry._EPS (point_segment_distance's denominator floor)
_BOX_SLACK = 1e-12  # segments_intersect's bounding-box slack


@njit(**READ)
def _on_seg(ox, oy, ex, ey, tx, ty, d, scale) -> bool:
    return (abs(d) <= scale
            and tx >= min(ox, ex) - _BOX_SLACK and tx <= max(ox, ex) + _BOX_SLACK
            and ty >= min(oy, ey) - _BOX_SLACK and ty <= max(oy, ey) + _BOX_SLACK)


@njit(**READ)
def seg_intersect(px, py, qx, qy, ax, ay, bx, by) -> bool:
    """Closed segments [p, q] and [a, b] meet: ``geometry.segments_intersect`` for one pair.

    Proper crossing when both orientation pairs are strictly opposite outside the round-off
    band ``scale = (|r| + |s| + 1)^2 1e-14`` (1-norms), touching when an endpoint is within
    the band of the other segment's line and inside its bounding box grown by 1e-12."""
    rx, ry, sx, sy = qx - px, qy - py, bx - ax, by - ay
    d1 = rx * (ay - py) - ry * (ax - px)  # side of a w.r.t. p->q
    d2 = rx * (by - py) - ry * (bx - px)
    d3 = sx * (py - ay) - sy * (px - ax)  # side of p w.r.t. a->b
    d4 = sx * (qy - ay) - sy * (qx - ax)
    t = abs(rx) + abs(ry) + abs(sx) + abs(sy) + 1.0
    scale = t * t * 1e-14
    if (((d1 > scale and d2 < -scale) or (d1 < -scale and d2 > scale))
            and ((d3 > scale and d4 < -scale) or (d3 < -scale and d4 > scale))):
        return True
    return (_on_seg(px, py, qx, qy, ax, ay, d1, scale) or _on_seg(px, py, qx, qy, bx, by, d2, scale)
            or _on_seg(ax, ay, bx, by, px, py, d3, scale)
            or _on_seg(ax, ay, bx, by, qx, qy, d4, scale))


@njit(**READ)
def point_seg_dist(x, y, ax, ay, bx, by) -> float:
    """``geometry.point_segment_distance`` for one point and segment: |x - proj| with the
    projection parameter t = clip((x - a).(b - a) / max(|b - a|^2, 1e-12), 0, 1)."""
    abx, aby = bx - ax, by - ay
    denom = max(abx * abx + aby * aby, _EPS)
    t = ((x - ax) * abx + (y - ay) * aby) / denom
    t = min(max(t, 0.0), 1.0)
    dx = x - (ax + t * abx)
    dy = y - (ay + t * aby)
    return math.sqrt(dx * dx + dy * dy)


@njit(**READ)
def seg_seg_dist(px, py, qx, qy, ax, ay, bx, by) -> float:
    """``geometry.segment_segment_distance`` for one pair: 0 where they meet, else the least of
    the four endpoint-to-segment distances."""
    if seg_intersect(px, py, qx, qy, ax, ay, bx, by):
        return 0.0
    return min(min(point_seg_dist(px, py, ax, ay, bx, by), point_seg_dist(qx, qy, ax, ay, bx, by)),
               min(point_seg_dist(ax, ay, px, py, qx, qy), point_seg_dist(bx, by, px, py, qx, qy)))


# ---------------------------------------------------------------------- LOS ellipsoid
@njit(**READ)
def edge_frame(xi, yi, xj, yj):
    """``ellipsoid.edge_frames`` for one edge: midpoint (p0x, p0y), length |x_j - x_i| and unit
    axis (ex, ey) = (x_j - x_i) / max(length, 1e-12); the normal is (-ey, ex)."""
    dx, dy = xj - xi, yj - yi
    length = math.sqrt(dx * dx + dy * dy)
    inv = max(length, 1e-12)
    return 0.5 * (xi + xj), 0.5 * (yi + yj), length, dx / inv, dy / inv


@njit(**READ)
def los_value(sx, sy, length, ex, ey, inv_d2):
    """(h, a, b, L) of ``ellipsoid.los_barrier`` for offset s = x_o - p0 from the midpoint:
    a = s.e, b = s.n, L = max(length, 1e-12), h = 4 a^2 / L^2 + b^2 / delta^2 - 1."""
    a = sx * ex + sy * ey
    b = sx * -ey + sy * ex
    big_l = max(length, 1e-12)
    h = 4.0 * (a * a) / (big_l * big_l) + (b * b) * inv_d2 - 1.0
    return h, a, b, big_l


@njit(**READ)
def los_gradients(a, b, big_l, ex, ey, inv_d2, exact):
    """dh/dx_i and dh/dx_j (gix, giy, gjx, gjy) of ``ellipsoid.los_barrier``: the paper's
    -Q s for both, or with ``exact`` the terms of dQ/dx (module docstring of ellipsoid)."""
    l2 = big_l * big_l
    ge = -4.0 * a / l2
    gn = -b * inv_d2
    nx, ny = -ey, ex
    if not exact:
        gx, gy = ge * ex + gn * nx, ge * ey + gn * ny
        return gx, gy, gx, gy
    l3 = math.pow(big_l, 3.0)
    ee = 8.0 * (a * a) / l3
    en = 2.0 * a * b * inv_d2 / big_l - 8.0 * a * b / l3
    return ((ge + ee) * ex + (gn + en) * nx, (ge + ee) * ey + (gn + en) * ny,
            (ge - ee) * ex + (gn - en) * nx, (ge - ee) * ey + (gn - en) * ny)
