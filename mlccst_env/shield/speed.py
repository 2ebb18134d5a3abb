"""The per-robot speed set U of the filter's QP: a box or an inscribed regular polygon.

The true limit |u_i| <= u_max is a disk, which a QP cannot hold as linear rows; the polygon
(default, 16 sides: 98.1 % of the disk's radius) or the box (+-u_max/sqrt 2, 63.7 % of its
area) lies inside it, so a solution in U is always within the speed limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..geometry import _kernels

__all__ = ["SpeedSet"]


@dataclass(frozen=True)
class SpeedSet:
    """The per-robot speed set U: a box or an inscribed regular polygon of radius u_max.

    ``vertices`` (n, 2); ``normals`` (n, 2) and ``offset`` give the polygon as
    ``normals @ u <= offset``; ``box`` is the half-width of the box (None for the polygon).
    """

    u_max: float
    kind: str
    sides: int

    @cached_property
    def box(self) -> float | None:
        return self.u_max / np.sqrt(2.0) if self.kind == "box" else None

    @cached_property
    def vertices(self) -> np.ndarray:
        b = self.box
        if b is not None:
            return np.array([[b, b], [-b, b], [-b, -b], [b, -b]])
        ang = 2 * np.pi * np.arange(self.sides) / self.sides
        return self.u_max * np.stack([np.cos(ang), np.sin(ang)], axis=1)

    @cached_property
    def normals(self) -> np.ndarray:
        ang = (2 * np.arange(self.sides) + 1) * np.pi / self.sides
        return np.stack([np.cos(ang), np.sin(ang)], axis=1)

    @cached_property
    def offset(self) -> float:
        return float(self.u_max * np.cos(np.pi / self.sides))

    def support(self, c: np.ndarray) -> np.ndarray:
        """max_{u in U} c^T u for each row of c (R, 2)."""
        b = self.box
        if b is not None:
            return b * np.abs(c).sum(axis=1)
        return (c @ self.vertices.T).max(axis=1)

    @cached_property
    def _kernel_args(self) -> tuple:
        box = self.box
        return (0.0 if box is None else float(box), np.ascontiguousarray(self.vertices),
                np.ascontiguousarray(self.normals), float(self.offset))

    def nearest(self, u: np.ndarray) -> np.ndarray:
        """Euclidean projection (N, 2) of each row of u onto U (the separable QP's solution;
        compiled, :func:`mlccst_env.kernels.speed_nearest`)."""
        box, verts, normals, offset = self._kernel_args
        return _kernels().speed_nearest(np.ascontiguousarray(u, dtype=np.float64), box, verts,
                                        normals, offset)

    def project(self, u: np.ndarray) -> np.ndarray:
        """A point of U for each row of u (N, 2): u scaled back radially until inside
        (compiled, :func:`mlccst_env.kernels.speed_project`)."""
        box, _, normals, offset = self._kernel_args
        return _kernels().speed_project(np.ascontiguousarray(u, dtype=np.float64), box, normals,
                                        offset)

    def excess(self, u: np.ndarray) -> float:
        """How far the farthest row of u (N, 2) is outside U (0 when all are inside;
        compiled, :func:`mlccst_env.kernels.speed_excess`)."""
        box, _, normals, offset = self._kernel_args
        return _kernels().speed_excess(np.ascontiguousarray(u, dtype=np.float64), box, normals,
                                       offset)
