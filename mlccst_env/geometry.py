"""Planar polygon geometry: validation, boundary samples, exact occlusion and distance tests.

Everything here is pure numpy over arrays; shapes are given in each docstring. Obstacles are
closed sets: a segment that touches an obstacle's boundary counts as occluded, and a point on
the boundary is at distance 0.

The central object is :class:`Obstacles`, an immutable set of simple polygons with their edges
stacked once into arrays ``edge_start`` / ``edge_end`` of shape (E, 2), so every query is one
broadcast over (queries x edges).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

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


def as_points(x, name: str = "points", n: int | None = None) -> np.ndarray:
    """Return ``x`` as a finite float array of shape (n, 2) or raise :class:`InputError`."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2 or (n is not None and a.shape[0] != n):
        want = f"({n}, 2)" if n is not None else "(n, 2)"
        raise InputError(f"{name} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise InputError(f"{name} has a non-finite entry at index {tuple(int(v) for v in bad)}")
    return a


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
        polys = [_validate_polygon(p, k) for k, p in enumerate(polygons)]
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

    # ------------------------------------------------------------------ candidate pairs
    def _pairs_by_box(self, lo: np.ndarray, hi: np.ndarray):
        """(query index (P,), polygon-edge index (P,)) for every edge of every polygon whose
        bounding box overlaps the query box [lo_s, hi_s] (two-level: polygons, then edges)."""
        plo, phi = self.bounds()
        hit = ((lo[:, None, 0] <= phi[None, :, 0]) & (hi[:, None, 0] >= plo[None, :, 0])
               & (lo[:, None, 1] <= phi[None, :, 1]) & (hi[:, None, 1] >= plo[None, :, 1]))
        qi, k = np.nonzero(hit)
        counts = self.offsets[k + 1] - self.offsets[k]
        qi = np.repeat(qi, counts)
        start = np.repeat(self.offsets[k] - np.concatenate([[0], np.cumsum(counts)[:-1]]),
                          counts)
        return qi, start + np.arange(len(qi))

    # ------------------------------------------------------------------ point queries
    def contains(self, x: np.ndarray) -> np.ndarray:
        """Bool (n,): point lies in the closed union of the polygons (crossing-number test)."""
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        if self.num_polygons == 0:
            return np.zeros(len(x), dtype=bool)
        qi, ei = self._pairs_by_box(x, x)
        a, b = self.edge_start[ei], self.edge_end[ei]
        px, py = x[qi, 0], x[qi, 1]
        straddle = (a[:, 1] > py) != (b[:, 1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        crossing = straddle & (px < xint)
        counts = np.zeros((len(x), self.num_polygons), dtype=np.int64)
        np.add.at(counts, (qi, self.edge_polygon[ei]), crossing.astype(np.int64))
        inside = np.any(counts % 2 == 1, axis=1)
        on_edge = np.zeros(len(x), dtype=bool)
        on_edge[qi[point_segment_distance(x[qi], a, b) <= 1e-12]] = True
        return inside | on_edge

    def distance_to_boundary(self, x: np.ndarray, cap: float = np.inf) -> np.ndarray:
        """Distance (n,) from each point to the nearest polygon edge, or ``cap`` where that is
        at least ``cap`` (then only edges within ``cap`` are looked at); inf without obstacles."""
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        if self.num_polygons == 0:
            return np.full(len(x), np.inf)
        if np.isfinite(cap):
            qi, ei = self._pairs_by_box(x - cap, x + cap)
        else:
            qi, ei = (a.ravel() for a in np.meshgrid(np.arange(len(x)),
                                                     np.arange(len(self.edge_start)),
                                                     indexing="ij"))
        d = np.full(len(x), cap, dtype=float)
        np.minimum.at(d, qi, point_segment_distance(x[qi], self.edge_start[ei], self.edge_end[ei]))
        return d

    def distance(self, x: np.ndarray, cap: float = np.inf) -> np.ndarray:
        """Exact distance (n,) from each point to the union of the polygons (0 inside), or
        ``cap`` where it is at least ``cap`` (fast for a small cap: only near edges are used)."""
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        d = self.distance_to_boundary(x, cap)
        return np.where(self.contains(x), 0.0, d)

    def signed_distance(self, x: np.ndarray, cap: float = np.inf) -> np.ndarray:
        """Signed distance (n,) to the union of the polygons: the exact distance outside, minus
        the depth (distance to the boundary) inside; ``cap`` where it is at least ``cap``
        (the depth inside is only exact up to ``cap`` as well, then ``-cap``)."""
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        d = self.distance_to_boundary(x, cap)
        return np.where(self.contains(x), -d, d)

    def nearest_boundary_point(self, x: np.ndarray) -> np.ndarray:
        """The nearest point (n, 2) on any polygon edge to each point of ``x`` (n, 2)
        (``x`` itself without obstacles)."""
        x = np.asarray(x, dtype=float).reshape(-1, 2)
        if self.num_polygons == 0 or len(x) == 0:
            return x.copy()
        a, b = self.edge_start[None], self.edge_end[None]  # (1, E, 2): a few edges per query
        ab = b - a
        t = np.clip(((x[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), _EPS), 0, 1)
        proj = a + t[..., None] * ab
        k = np.argmin(((x[:, None] - proj) ** 2).sum(-1), axis=1)
        return proj[np.arange(len(x)), k]

    # ------------------------------------------------------------------ segment queries
    def near_edges(self, p: np.ndarray, q: np.ndarray, pad: float = 0.0):
        """Pairs (segment index (P,), polygon-edge index (P,)) whose bounding boxes, the
        segment's grown by ``pad``, overlap: the only edges a segment query has to look at."""
        lo = np.minimum(p, q) - pad
        hi = np.maximum(p, q) + pad
        si, ei = self._pairs_by_box(lo, hi)
        a, b = self.edge_start[ei], self.edge_end[ei]
        elo, ehi = np.minimum(a, b), np.maximum(a, b)
        keep = np.all((lo[si] <= ehi) & (hi[si] >= elo), axis=1)
        return si[keep], ei[keep]

    def segments_occluded(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Bool (S,): the closed segment [p_s, q_s] meets some polygon.

        A segment meets a simple polygon iff it crosses or touches the polygon's boundary, or
        lies wholly inside it (then its endpoint is inside). ``p, q`` are (S, 2).
        """
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        if self.num_polygons == 0 or len(p) == 0:
            return np.zeros(len(p), dtype=bool)
        si, ei = self.near_edges(p, q)
        crossing = segments_intersect(p[si], q[si], self.edge_start[ei], self.edge_end[ei])
        hit = np.zeros(len(p), dtype=bool)
        hit[si[crossing]] = True
        # no boundary crossing: the segment is inside a polygon iff its endpoint is
        rest = ~hit
        if np.any(rest):
            hit[rest] = self.contains(p[rest])
        return hit

    def segment_clearance(self, p: np.ndarray, q: np.ndarray, cap: float = np.inf,
                          clear: bool = False) -> np.ndarray:
        """Distance (S,) between each segment [p_s, q_s] and the union of polygons (0 if
        occluded), or ``cap`` where it is at least ``cap`` (only edges within ``cap`` of the
        segment's bounding box are looked at, which is what makes a finite cap fast).
        ``clear=True`` promises the segments are known to be occlusion-free (skips that test)."""
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        if self.num_polygons == 0:
            return np.full(len(p), cap)
        if np.isfinite(cap):
            si, ei = self.near_edges(p, q, pad=cap)
        else:
            si, ei = (a.ravel() for a in np.meshgrid(np.arange(len(p)),
                                                     np.arange(len(self.edge_start)),
                                                     indexing="ij"))
        dist = segment_segment_distance(p[si], q[si], self.edge_start[ei], self.edge_end[ei])
        d = np.full(len(p), cap, dtype=float)
        np.minimum.at(d, si, dist)
        if clear:
            return d
        return np.where(self.segments_occluded(p, q), 0.0, d)


def box(lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    """Vertices (4, 2) of the axis-aligned box with corners ``lo``, ``hi`` (counter-clockwise)."""
    (x0, y0), (x1, y1) = lo, hi
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)
