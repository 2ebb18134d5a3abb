"""Obstacle shapes of the map generator (:mod:`.generate`): pure numpy, one seeded draw each.

Every free-standing shape is drawn centred at the origin (:func:`draw_shape`) and placed by the
generator; a door wall (:func:`door_wall`) spans the whole workspace and is 2 or 3 boxes with
1 or 2 gaps (the doors) between them. All polygons are simple and non-degenerate, so
:meth:`mlccst_env.geometry.Obstacles.from_polygons` accepts them.

====================  ========================================================================
kind                  shape (extent ``e`` drawn in the ``obstacle_size`` range)
====================  ========================================================================
``box``               axis-aligned box, sides in [0.3 e, e]
``rotated_box``       box with sides in [0.3 e, e], turned by a uniform angle
``convex``            3-8 points at sorted angles (gaps <= 0.9 pi) on an ellipse of semi-axes
                      in [0.25 e, 0.5 e], turned by a uniform angle
``l_wall``            L of arms in [0.5 e, e] (at least twice the wall thickness) and the
                      wall thickness, turned by a multiple of 90 degrees plus up to 20
``u_wall``            U of width in [0.6 e, e] (its pocket at least ``pocket`` wide), depth in
                      [0.5 e, e] and the wall thickness, turned like the L
``door``              a wall across the workspace (vertical or horizontal) at a uniform
                      position in its middle 60 %, with 1 or 2 doors of width in
                      ``door_width``
====================  ========================================================================
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FREE_KINDS", "KINDS", "door_wall", "draw_shape"]

#: every obstacle kind the generator knows
KINDS = ("box", "rotated_box", "convex", "l_wall", "u_wall", "door")
#: the kinds placed anywhere (``door`` spans the workspace)
FREE_KINDS = KINDS[:-1]


def _rotate(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return v @ np.array([[c, s], [-s, c]])


def _box(w: float, h: float) -> np.ndarray:
    return np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])


def _wall_angle(rng: np.random.Generator) -> float:
    return float(rng.integers(4)) * (math.pi / 2) + float(rng.uniform(-1, 1)) * math.radians(20)


def draw_shape(kind: str, rng: np.random.Generator, extent: float, thickness: float,
               pocket: float) -> np.ndarray:
    """Vertices (V, 2) of one free-standing shape of ``kind`` centred at its bounding box's
    centre (module docstring); ``thickness`` is the L / U wall thickness and ``pocket`` the
    narrowest a U's pocket may be."""
    e = float(extent)
    if kind == "box":
        return _box(*rng.uniform(0.3 * e, e, size=2))
    if kind == "rotated_box":
        return _rotate(_box(*rng.uniform(0.3 * e, e, size=2)), rng.uniform(0, math.pi))
    if kind == "convex":
        k = int(rng.integers(3, 9))
        while True:  # sorted angles without a gap beyond 0.9 pi (no sliver)
            ang = np.sort(rng.uniform(0, 2 * math.pi, size=k))
            gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * math.pi]))
            if gaps.max() <= 0.9 * math.pi and gaps.min() >= 0.15:
                break
        a, b = rng.uniform(0.25 * e, 0.5 * e, size=2)
        v = _rotate(np.stack([a * np.cos(ang), b * np.sin(ang)], axis=1),
                    rng.uniform(0, math.pi))
    elif kind == "l_wall":
        t = thickness
        a, b = np.maximum(rng.uniform(0.5 * e, e, size=2), 2 * t)
        v = np.array([[0, 0], [a, 0], [a, t], [t, t], [t, b], [0, b]], dtype=float)
        v = _rotate(v, _wall_angle(rng))
    elif kind == "u_wall":
        t = thickness
        w = max(float(rng.uniform(0.6 * e, e)), pocket + 2 * t)
        d = max(float(rng.uniform(0.5 * e, e)), 2 * t)
        v = np.array([[0, 0], [w, 0], [w, d], [w - t, d], [w - t, t], [t, t], [t, d], [0, d]],
                     dtype=float)
        v = _rotate(v, _wall_angle(rng))
    else:
        raise ValueError(f"unknown free-standing obstacle kind {kind!r}")
    return v - 0.5 * (v.min(axis=0) + v.max(axis=0))


def door_wall(rng: np.random.Generator, workspace: np.ndarray, thickness: float,
              door_width: tuple[float, float], vertical: bool) -> list[np.ndarray]:
    """The boxes (2 or 3) of a wall across ``workspace`` with 1 or 2 doors (module
    docstring); a piece shorter than the thickness is left out (the door then opens onto
    the border)."""
    ws = np.asarray(workspace, dtype=float)
    ax = 0 if vertical else 1  # the wall's position runs along this axis
    lo, hi = ws[0, ax], ws[1, ax]
    mid = float(rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo)))
    a, b = ws[0, 1 - ax], ws[1, 1 - ax]  # the wall runs from a to b
    n_doors = int(rng.integers(1, 3))
    widths = rng.uniform(*door_width, size=n_doors)
    # door centres in the wall's middle 80 %, at least a door width plus 0.2 m apart
    span = b - a
    centres = np.sort(rng.uniform(a + 0.1 * span + widths.max(), b - 0.1 * span - widths.max(),
                                  size=n_doors))
    if n_doors == 2 and centres[1] - centres[0] < widths.sum() + 0.2:
        centres, widths, n_doors = centres[:1], widths[:1], 1
    cuts = [a]
    for c, w in zip(centres, widths, strict=True):
        cuts += [c - w / 2, c + w / 2]
    cuts.append(b)
    pieces = []
    for s, t in zip(cuts[0::2], cuts[1::2], strict=True):
        if t - s < thickness:
            continue
        if vertical:
            pieces.append(np.array([[mid - thickness / 2, s], [mid + thickness / 2, s],
                                    [mid + thickness / 2, t], [mid - thickness / 2, t]]))
        else:
            pieces.append(np.array([[s, mid - thickness / 2], [t, mid - thickness / 2],
                                    [t, mid + thickness / 2], [s, mid + thickness / 2]]))
    return pieces
