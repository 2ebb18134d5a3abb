"""Planar polygon geometry: validation, boundary samples, exact occlusion and distance tests.

Everything here is pure numpy over arrays; shapes are given in each docstring. Obstacles are
closed sets: a segment that touches an obstacle's boundary counts as occluded, and a point on
the boundary is at distance 0.

The central object is :class:`Obstacles`, an immutable set of simple polygons with their edges
stacked once into arrays ``edge_start`` / ``edge_end`` of shape (E, 2). Its queries run as
compiled kernels (:mod:`mlccst_env.kernels`, one pass, polygon boxes as a prefilter); their
numpy oracles are in ``tests/oracles.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import validation as V
from .errors import InputError, ScenarioError

__all__ = [
    "GEOM_TOL",
    "Obstacles",
    "as_points",
    "point_segment_distance",
    "segment_segment_distance",
    "segments_intersect",
]

_EPS = 1e-12
#: metres of round-off the exact-geometry checks allow before a limit counts as crossed
#: (the filter's next-state check, the collision metric)
GEOM_TOL = 1e-9


def as_points(x, name: str = "points", n: int | None = None, finite: bool = True) -> np.ndarray:
    """Return ``x`` as a finite C-contiguous float64 array of shape (n, 2) (the layout the
    compiled kernels take) or raise :class:`InputError`; ``finite=False`` leaves the finite
    check to the caller (a kernel that checks its inputs itself)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or (n is not None and a.shape[0] != n):
        want = f"({n}, 2)" if n is not None else "(n, 2)"
        raise InputError(f"{name} must have shape {want}, got {a.shape}")
    if finite and not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0]
        raise InputError(f"{name} has a non-finite entry at index {tuple(int(v) for v in bad)}")
    return a


def _points(x) -> np.ndarray:
    """``x`` as the C-contiguous float64 (n, 2) array the kernels are compiled for."""
    return np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 2)


_KERNELS = None


def _kernels():
    """The compiled kernel package (imported on first use: it loads numba)."""
    global _KERNELS
    if _KERNELS is None:
        from . import kernels

        _KERNELS = kernels
    return _KERNELS


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def segments_intersect(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closed segment intersection test, broadcast over leading dimensions.

    ``p, q, a, b`` broadcast to (..., 2); returns bool (...) true where segment [p, q] meets
    segment [a, b] (touching and collinear overlap included). Orientation tests use a
    round-off band scaled to the coordinates, so touching counts as meeting.
    """
    px, py, qx, qy = p[..., 0], p[..., 1], q[..., 0], q[..., 1]
    ax, ay, bx, by = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    rx, ry, sx, sy = qx - px, qy - py, bx - ax, by - ay
    d1 = rx * (ay - py) - ry * (ax - px)  # side of a w.r.t. p->q
    d2 = rx * (by - py) - ry * (bx - px)
    d3 = sx * (py - ay) - sy * (px - ax)  # side of p w.r.t. a->b
    d4 = sx * (qy - ay) - sy * (qx - ax)
    scale = (np.abs(rx) + np.abs(ry) + np.abs(sx) + np.abs(sy) + 1.0) ** 2 * 1e-14
    proper = (((d1 > scale) & (d2 < -scale)) | ((d1 < -scale) & (d2 > scale))) & (
        ((d3 > scale) & (d4 < -scale)) | ((d3 < -scale) & (d4 > scale))
    )

    def on_seg(ox, oy, ex, ey, tx, ty, d):
        # point t collinear with [o, e] (|d| within the band) and inside its bounding box
        return ((np.abs(d) <= scale)
                & (tx >= np.minimum(ox, ex) - 1e-12) & (tx <= np.maximum(ox, ex) + 1e-12)
                & (ty >= np.minimum(oy, ey) - 1e-12) & (ty <= np.maximum(oy, ey) + 1e-12))

    touch = (on_seg(px, py, qx, qy, ax, ay, d1) | on_seg(px, py, qx, qy, bx, by, d2)
             | on_seg(ax, ay, bx, by, px, py, d3) | on_seg(ax, ay, bx, by, qx, qy, d4))
    return proper | touch


def point_segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance from points ``x`` to segments [a, b], broadcast over (..., 2)."""
    ab = b - a
    denom = np.maximum((ab * ab).sum(-1), _EPS)
    t = np.clip(((x - a) * ab).sum(-1) / denom, 0.0, 1.0)
    proj = a + t[..., None] * ab
    return np.linalg.norm(x - proj, axis=-1)


def segment_segment_distance(p, q, a, b) -> np.ndarray:
    """Distance between closed segments [p, q] and [a, b] (0 where they intersect)."""
    d = np.minimum(
        np.minimum(point_segment_distance(p, a, b), point_segment_distance(q, a, b)),
        np.minimum(point_segment_distance(a, p, q), point_segment_distance(b, p, q)),
    )
    return np.where(segments_intersect(p, q, a, b), 0.0, d)


def _validate_polygon(vertices, k: int) -> np.ndarray:
    try:
        v = as_points(vertices, name=f"obstacles[{k}].vertices")
    except InputError as exc:
        raise ScenarioError(str(exc)) from None
    if len(v) < 3:
        raise ScenarioError(f"obstacles[{k}].vertices needs at least 3 vertices, got {len(v)}")
    n = len(v)
    a, b = v, np.roll(v, -1, axis=0)
    i, j = np.triu_indices(n, k=2)
    keep = ~((i == 0) & (j == n - 1))  # first and last edges are adjacent
    i, j = i[keep], j[keep]
    hit = segments_intersect(a[i], b[i], a[j], b[j])
    if np.any(hit):
        e = int(np.flatnonzero(hit)[0])
        raise ScenarioError(
            f"obstacles[{k}] is not a simple polygon: edges {int(i[e])} and {int(j[e])} cross"
        )
    area2 = float(np.sum(_cross(v, np.roll(v, -1, axis=0))))
    if abs(area2) < 1e-12:
        raise ScenarioError(f"obstacles[{k}] has zero area")
    if area2 < 0:  # store counter-clockwise
        v = v[::-1].copy()
    # adjacent edges must not fold back onto each other
    nxt = np.roll(v, -1, axis=0) - v
    prv = v - np.roll(v, 1, axis=0)
    fold = (np.abs(_cross(prv, nxt)) < 1e-12) & ((prv * nxt).sum(-1) < 0)
    if np.any(fold):
        raise ScenarioError(f"obstacles[{k}] folds back on itself at vertex {int(np.argmax(fold))}")
    return v


@dataclass(frozen=True)
class Obstacles:
    """An immutable set of K simple polygons.

    Build it with :meth:`from_polygons`. Attributes (all read-only arrays):

    - ``vertices`` (V, 2) and ``offsets`` (K+1,): polygon k is
      ``vertices[offsets[k]:offsets[k+1]]``,
      counter-clockwise;
    - ``edge_start``, ``edge_end`` (E, 2) with E = V: every polygon edge once;
    - ``edge_polygon`` (E,): which polygon each edge belongs to.
    """

    vertices: np.ndarray
    offsets: np.ndarray
    edge_start: np.ndarray = field(repr=False)
    edge_end: np.ndarray = field(repr=False)
    edge_polygon: np.ndarray = field(repr=False)

    @classmethod
    def from_polygons(cls, polygons: Sequence) -> Obstacles:
        """Validate and stack polygons (each (V_k, 2), any orientation, simple, non-degenerate)."""
        if isinstance(polygons, np.ndarray) and polygons.ndim == 2:
            raise InputError(f"from_polygons takes a list of polygons, got one (V, 2) array "
                             f"{polygons.shape}: pass [vertices]")
        if not V.is_sequence(polygons):
            raise InputError(f"from_polygons takes a list of (V, 2) vertex arrays, got "
                             f"{type(polygons).__name__}")
        return cls._stack([_validate_polygon(p, k) for k, p in enumerate(polygons)])

    @classmethod
    def concatenate(cls, parts: Sequence[Obstacles]) -> Obstacles:
        """The polygons of ``parts`` (validated sets), in order, as one set: the same as
        :meth:`from_polygons` of their polygons, without validating them again."""
        return cls._stack([v for part in parts for v in part.polygons()])

    @classmethod
    def _stack(cls, polys: list[np.ndarray]) -> Obstacles:
        """One set of validated counter-clockwise polygons."""
        if polys:
            verts = np.concatenate(polys)
            counts = np.array([len(p) for p in polys])
        else:
            verts = np.zeros((0, 2))
            counts = np.zeros(0, dtype=int)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        nxt = np.arange(len(verts)) + 1
        nxt[offsets[1:] - 1] = offsets[:-1]
        edge_polygon = np.repeat(np.arange(len(polys)), counts).astype(np.int64)
        for arr in (verts,):
            arr.setflags(write=False)
        obj = cls(verts, offsets, verts, verts[nxt].copy(), edge_polygon)
        for arr in (obj.offsets, obj.edge_end, obj.edge_polygon):
            arr.setflags(write=False)
        return obj

    @classmethod
    def empty(cls) -> Obstacles:
        return cls.from_polygons([])

    # ------------------------------------------------------------------ basic facts
    @property
    def num_polygons(self) -> int:
        return len(self.offsets) - 1

    def polygon(self, k: int) -> np.ndarray:
        """Vertices (V_k, 2) of polygon k."""
        return self.vertices[self.offsets[k] : self.offsets[k + 1]]

    def polygons(self) -> list[np.ndarray]:
        return [self.polygon(k) for k in range(self.num_polygons)]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (lo, hi) of each polygon, each (K, 2) (computed once)."""
        cached = self.__dict__.get("_bounds")
        if cached is None:
            if self.num_polygons == 0:
                cached = (np.zeros((0, 2)), np.zeros((0, 2)))
            else:
                cached = (np.minimum.reduceat(self.vertices, self.offsets[:-1], axis=0),
                          np.maximum.reduceat(self.vertices, self.offsets[:-1], axis=0))
            self.__dict__["_bounds"] = cached  # frozen dataclass: a private cache entry
        return cached

    # ------------------------------------------------------------------ discretisation
    def sample_boundary(self, spacing: float) -> np.ndarray:
        """Boundary samples (F, 2): every vertex plus evenly spaced points on every edge.

        Each edge of length l is cut into ``ceil(l / spacing)`` equal pieces, so consecutive
        samples along the boundary are never more than ``spacing`` apart and every vertex is a
        sample. The filter relies on both facts (see ``mlccst_env.shield``).
        """
        if not spacing > 0:
            raise InputError(f"spacing must be > 0, got {spacing}")
        if self.num_polygons == 0:
            return np.zeros((0, 2))
        a, b = self.edge_start, self.edge_end
        length = np.linalg.norm(b - a, axis=1)
        pieces = np.maximum(1, np.ceil(length / spacing - 1e-9)).astype(np.int64)
        edge_of = np.repeat(np.arange(len(a)), pieces)
        first = np.concatenate([[0], np.cumsum(pieces)[:-1]])
        t = (np.arange(len(edge_of)) - first[edge_of]) / pieces[edge_of]
        return a[edge_of] + t[:, None] * (b - a)[edge_of]

    # ------------------------------------------------------------------ compiled queries
    def kernel_arrays(self) -> tuple:
        """The packed arrays the compiled kernels take (built once per obstacle set; see
        :func:`mlccst_env.kernels.prepare_obstacles`)."""
        cached = self.__dict__.get("_kernel_arrays")
        if cached is None:
            cached = _kernels().prepare_obstacles(self)
            self.__dict__["_kernel_arrays"] = cached  # frozen dataclass: a private cache entry
        return cached

    # ------------------------------------------------------------------ point queries
    def contains(self, x: np.ndarray) -> np.ndarray:
        """Bool (n,): point lies in the closed union of the polygons (crossing number, and
        within 1e-12 of an edge counts as on it)."""
        return _kernels().contains(_points(x), self.kernel_arrays())

    def distance(self, x: np.ndarray, cap: float = np.inf) -> np.ndarray:
        """Exact distance (n,) from each point to the union of the polygons (0 inside), or
        ``cap`` where it is at least ``cap`` (fast for a small cap: only near edges are used);
        inf without obstacles."""
        return _kernels().point_distance(_points(x), self.kernel_arrays(), float(cap))

    def signed_distance(self, x: np.ndarray, cap: float = np.inf) -> np.ndarray:
        """Signed distance (n,) to the union of the polygons: the exact distance outside, minus
        the depth (distance to the boundary) inside; ``cap`` where it is at least ``cap``
        (the depth inside is only exact up to ``cap`` as well, then ``-cap``); inf without
        obstacles."""
        return _kernels().signed_distance(_points(x), self.kernel_arrays(), float(cap))

    def nearest_boundary_point(self, x: np.ndarray) -> np.ndarray:
        """The nearest point (n, 2) on any polygon edge to each point of ``x`` (n, 2)
        (``x`` itself without obstacles). Plain numpy over every edge: for the rare paths
        (recovery from unsafe states, stress policies), not the per-step ones."""
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        if self.num_polygons == 0 or len(x) == 0:
            return x.copy()
        a, b = self.edge_start[None], self.edge_end[None]
        ab = b - a
        t = np.clip(((x[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), _EPS), 0, 1)
        proj = a + t[..., None] * ab
        k = np.argmin(((x[:, None] - proj) ** 2).sum(-1), axis=1)
        return proj[np.arange(len(x)), k]

    # ------------------------------------------------------------------ segment queries
    def segments_occluded(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Bool (S,): the closed segment [p_s, q_s] meets some polygon (crosses or touches a
        boundary, or lies inside a polygon). ``p, q`` are (S, 2)."""
        return _kernels().segments_occluded(_points(p), _points(q), self.kernel_arrays())

    def segment_clearance(self, p: np.ndarray, q: np.ndarray, cap: float = np.inf,
                          clear: bool = False) -> np.ndarray:
        """Distance (S,) between each segment [p_s, q_s] and the union of polygons (0 if
        occluded), or ``cap`` where it is at least ``cap`` (only edges within ``cap`` of the
        segment's bounding box are looked at, which is what makes a finite cap fast).
        ``clear=True`` promises the segments are known to be occlusion-free (skips that test)."""
        return _kernels().segment_clearance(_points(p), _points(q), self.kernel_arrays(),
                                            float(cap), bool(clear))


def box(lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    """Vertices (4, 2) of the axis-aligned box with corners ``lo``, ``hi`` (counter-clockwise)."""
    (x0, y0), (x1, y1) = lo, hi
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)
