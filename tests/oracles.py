"""Numpy reference implementations (test oracles) of the package's compiled kernels.

The package computes these with numba kernels (``mlccst_env.kernels``); the tests compare
kernel against oracle on random and degenerate inputs (booleans bit-for-bit, floats to 1e-12).
These are the numpy versions the package used before the kernels, kept here only for that.

- polygon queries of :class:`mlccst_env.geometry.Obstacles` (two-level box prefilters, then
  exact tests): :func:`contains`, :func:`distance_to_boundary`, :func:`distance`,
  :func:`signed_distance`, :func:`segments_occluded`, :func:`segment_clearance`;
- the LOS graph's range search: :func:`range_edges`, :func:`los_edges`;
- the tree stage: :func:`connectivity_weights`, :func:`los_weights`, :func:`tree_order`,
  :func:`spanning_tree` (scipy's MST on the edges' ranks);
- the barrier rows, one builder per kind (``shield.barriers`` has the maths table):
  :func:`safety_rows`, :func:`obstacle_rows`, :func:`wall_rows`, :func:`range_rows`,
  :func:`los_rows`, with the pruning radii.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import cKDTree

from mlccst_env.geometry import point_segment_distance, segment_segment_distance, segments_intersect
from mlccst_env.shield import barriers as B
from mlccst_env.shield.ellipsoid import edge_frames, los_barrier


def pairs_by_box(obs, lo: np.ndarray, hi: np.ndarray):
    """(query index (P,), polygon-edge index (P,)) for every edge of every polygon whose
    bounding box overlaps the query box [lo_s, hi_s] (two-level: polygons, then edges)."""
    plo, phi = obs.bounds()
    hit = ((lo[:, None, 0] <= phi[None, :, 0]) & (hi[:, None, 0] >= plo[None, :, 0])
           & (lo[:, None, 1] <= phi[None, :, 1]) & (hi[:, None, 1] >= plo[None, :, 1]))
    qi, k = np.nonzero(hit)
    counts = obs.offsets[k + 1] - obs.offsets[k]
    qi = np.repeat(qi, counts)
    start = np.repeat(obs.offsets[k] - np.concatenate([[0], np.cumsum(counts)[:-1]]),
                      counts)
    return qi, start + np.arange(len(qi))

# ------------------------------------------------------------------ point queries
def contains(obs, x: np.ndarray) -> np.ndarray:
    """Bool (n,): point lies in the closed union of the polygons (crossing-number test)."""
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    if obs.num_polygons == 0:
        return np.zeros(len(x), dtype=bool)
    qi, ei = pairs_by_box(obs, x, x)
    a, b = obs.edge_start[ei], obs.edge_end[ei]
    px, py = x[qi, 0], x[qi, 1]
    straddle = (a[:, 1] > py) != (b[:, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    crossing = straddle & (px < xint)
    counts = np.zeros((len(x), obs.num_polygons), dtype=np.int64)
    np.add.at(counts, (qi, obs.edge_polygon[ei]), crossing.astype(np.int64))
    inside = np.any(counts % 2 == 1, axis=1)
    on_edge = np.zeros(len(x), dtype=bool)
    on_edge[qi[point_segment_distance(x[qi], a, b) <= 1e-12]] = True
    return inside | on_edge

def distance_to_boundary(obs, x: np.ndarray, cap: float = np.inf) -> np.ndarray:
    """Distance (n,) from each point to the nearest polygon edge, or ``cap`` where that is
    at least ``cap`` (then only edges within ``cap`` are looked at); inf without obstacles."""
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    if obs.num_polygons == 0:
        return np.full(len(x), np.inf)
    if np.isfinite(cap):
        qi, ei = pairs_by_box(obs, x - cap, x + cap)
    else:
        qi, ei = (a.ravel() for a in np.meshgrid(np.arange(len(x)),
                                                 np.arange(len(obs.edge_start)),
                                                 indexing="ij"))
    d = np.full(len(x), cap, dtype=float)
    np.minimum.at(d, qi, point_segment_distance(x[qi], obs.edge_start[ei], obs.edge_end[ei]))
    return d

def distance(obs, x: np.ndarray, cap: float = np.inf) -> np.ndarray:
    """Exact distance (n,) from each point to the union of the polygons (0 inside), or
    ``cap`` where it is at least ``cap`` (fast for a small cap: only near edges are used)."""
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    d = distance_to_boundary(obs, x, cap)
    return np.where(contains(obs, x), 0.0, d)

def signed_distance(obs, x: np.ndarray, cap: float = np.inf) -> np.ndarray:
    """Signed distance (n,) to the union of the polygons: the exact distance outside, minus
    the depth (distance to the boundary) inside; ``cap`` where it is at least ``cap``
    (the depth inside is only exact up to ``cap`` as well, then ``-cap``)."""
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    d = distance_to_boundary(obs, x, cap)
    return np.where(contains(obs, x), -d, d)

def near_edges(obs, p: np.ndarray, q: np.ndarray, pad: float = 0.0):
    """Pairs (segment index (P,), polygon-edge index (P,)) whose bounding boxes, the
    segment's grown by ``pad``, overlap: the only edges a segment query has to look at."""
    lo = np.minimum(p, q) - pad
    hi = np.maximum(p, q) + pad
    si, ei = pairs_by_box(obs, lo, hi)
    a, b = obs.edge_start[ei], obs.edge_end[ei]
    elo, ehi = np.minimum(a, b), np.maximum(a, b)
    keep = np.all((lo[si] <= ehi) & (hi[si] >= elo), axis=1)
    return si[keep], ei[keep]

def segments_occluded(obs, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Bool (S,): the closed segment [p_s, q_s] meets some polygon.

    A segment meets a simple polygon iff it crosses or touches the polygon's boundary, or
    lies wholly inside it (then its endpoint is inside). ``p, q`` are (S, 2).
    """
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    q = np.asarray(q, dtype=float).reshape(-1, 2)
    if obs.num_polygons == 0 or len(p) == 0:
        return np.zeros(len(p), dtype=bool)
    si, ei = near_edges(obs, p, q)
    crossing = segments_intersect(p[si], q[si], obs.edge_start[ei], obs.edge_end[ei])
    hit = np.zeros(len(p), dtype=bool)
    hit[si[crossing]] = True
    # no boundary crossing: the segment is inside a polygon iff its endpoint is
    rest = ~hit
    if np.any(rest):
        hit[rest] = contains(obs, p[rest])
    return hit

def segment_clearance(obs, p: np.ndarray, q: np.ndarray, cap: float = np.inf,
                      clear: bool = False) -> np.ndarray:
    """Distance (S,) between each segment [p_s, q_s] and the union of polygons (0 if
    occluded), or ``cap`` where it is at least ``cap`` (only edges within ``cap`` of the
    segment's bounding box are looked at, which is what makes a finite cap fast).
    ``clear=True`` promises the segments are known to be occlusion-free (skips that test)."""
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    q = np.asarray(q, dtype=float).reshape(-1, 2)
    if obs.num_polygons == 0:
        return np.full(len(p), cap)
    if np.isfinite(cap):
        si, ei = near_edges(obs, p, q, pad=cap)
    else:
        si, ei = (a.ravel() for a in np.meshgrid(np.arange(len(p)),
                                                 np.arange(len(obs.edge_start)),
                                                 indexing="ij"))
    dist = segment_segment_distance(p[si], q[si], obs.edge_start[ei], obs.edge_end[ei])
    d = np.full(len(p), cap, dtype=float)
    np.minimum.at(d, si, dist)
    if clear:
        return d
    return np.where(segments_occluded(obs, p, q), 0.0, d)


def range_edges(x: np.ndarray, r_comm: float) -> np.ndarray:
    """Pairs (E, 2) with ``|x_i - x_j| <= r_comm``, i < j, lexicographic (cKDTree)."""
    if len(x) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = cKDTree(x).query_pairs(r_comm, output_type="ndarray").astype(np.int64)
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pairs.sort(axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def los_edges(x: np.ndarray, obs, r_comm: float) -> np.ndarray:
    """Edges (E, 2) of the LOS graph: within ``r_comm`` and not occluded (exact test)."""
    e = range_edges(x, r_comm)
    if len(e) == 0 or obs.num_polygons == 0:
        return e
    return e[~segments_occluded(obs, x[e[:, 0]], x[e[:, 1]])]


def connectivity_weights(x, u_hat, edges, r_comm, gamma) -> np.ndarray:
    """w^d (E,) of each edge (E, 2)."""
    i, j = edges[:, 0], edges[:, 1]
    d = x[i] - x[j]
    return -2 * np.einsum("ek,ek->e", d, u_hat[i] - u_hat[j]) + gamma * (
        r_comm**2 - (d * d).sum(1)
    )


def los_weights(x, u_hat, edges, delta_e, sample_mean, sample_cov, gamma) -> np.ndarray:
    """w^los (E,) from the samples' mean (2,) and population covariance (2, 2)."""
    xi, xj = x[edges[:, 0]], x[edges[:, 1]]
    p0, length, e, n = edge_frames(xi, xj)
    m = sample_mean[None] - p0
    inv_a2 = 4.0 / np.maximum(length, 1e-12) ** 2
    inv_b2 = 1.0 / np.asarray(delta_e, dtype=float) ** 2

    def qform(v, w):  # v^T Q w for rows of v, w
        return inv_a2 * np.einsum("ek,ek->e", v, e) * np.einsum("ek,ek->e", w, e) + inv_b2 * (
            np.einsum("ek,ek->e", v, n) * np.einsum("ek,ek->e", w, n)
        )

    tr_q_sigma = inv_a2 * np.einsum("ek,kl,el->e", e, sample_cov, e) + inv_b2 * np.einsum(
        "ek,kl,el->e", n, sample_cov, n
    )
    mean_h = tr_q_sigma + qform(m, m) - 1.0
    return -qform(m, u_hat[edges[:, 0]] + u_hat[edges[:, 1]]) + gamma * mean_h


def tree_order(edges, groups, weights, penalised) -> np.ndarray:
    """Indices of ``edges`` in the lexicographic Kruskal order described in the module doc."""
    cross = groups[edges[:, 0]] != groups[edges[:, 1]]
    block = 2 * cross.astype(np.int64) + penalised.astype(np.int64)
    return np.lexsort((np.arange(len(edges)), -weights, block))


def spanning_tree(n: int, edges, groups, weights, penalised) -> np.ndarray:
    """Subgroup-first maximum spanning tree (or forest) of the candidate graph.

    :param n: number of robots.
    :param edges: candidate edges (E, 2), i < j.
    :param groups: subgroup label of each robot (n,).
    :param weights: w (E,), higher is preferred; any sign.
    :param penalised: bool (E,), edges ranked after the unpenalised ones of their block.
    :returns: tree edges (T, 2) sorted, T = n - components.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) == 0 or n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    order = tree_order(edges, np.asarray(groups), np.asarray(weights), np.asarray(penalised))
    rank = np.empty(len(edges))
    rank[order] = np.arange(1, len(edges) + 1, dtype=float)
    graph = coo_matrix((rank, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    mst = minimum_spanning_tree(graph).tocoo()
    tree = np.sort(np.stack([mst.row, mst.col], axis=1).astype(np.int64), axis=1)
    return tree[np.lexsort((tree[:, 1], tree[:, 0]))]


# ---------------------------------------------------------------------- radii for pruning
def _pair_radius(u_max, gamma, r):
    return (4 * u_max + np.sqrt(16 * u_max**2 + 4 * gamma**2 * r**2)) / (2 * gamma)


def _point_radius(u_max, gamma, r):
    return (2 * u_max + np.sqrt(4 * u_max**2 + 4 * gamma**2 * r**2)) / (2 * gamma)


def los_search_radius(length, delta, u_max, gamma, margin, derivative):
    """Radius (E,) around each edge midpoint outside which every LOS row is implied."""
    L = np.maximum(length, 1e-9)
    C = 2 * u_max * np.maximum(2.0 / L, 1.0 / delta)
    K = 0.0 if derivative == "paper" else 2 * u_max * (2.0 / L + 0.5 / delta + 2 * delta / L**2)
    a = gamma - K
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = (C + np.sqrt(C**2 + 4 * a * (gamma + margin))) / (2 * a)
    rho = np.where(a > 0, rho, np.inf)
    return rho * np.maximum(0.5 * L, delta)


# ---------------------------------------------------------------------- row builders
def safety_rows(x, r_safe, gamma, u_max, prune: bool) -> B.Rows:
    """Robot-robot rows for every pair (pairs beyond the pruning radius never built)."""
    n = len(x)
    if prune:
        pairs = cKDTree(x).query_pairs(_pair_radius(u_max, gamma, r_safe), output_type="ndarray")
        pairs = pairs.reshape(-1, 2)
    else:
        pairs = np.stack(np.triu_indices(n, k=1), axis=1)
    i, j = pairs[:, 0], pairs[:, 1]
    d = x[i] - x[j]
    h = (d * d).sum(1) - r_safe**2
    return B.Rows.make(i, -2 * d, j, 2 * d, gamma * h, B.SAFETY)


def obstacle_rows(x, samples, r, gamma, u_max, prune: bool, sample_tree=None) -> B.Rows:
    """Robot-to-boundary-sample rows (only samples within the pruning radius when pruning)."""
    n, f = len(x), len(samples)
    if f == 0:
        return B.Rows.concat([])
    if prune:
        tree = sample_tree if sample_tree is not None else cKDTree(samples)
        m = cKDTree(x).sparse_distance_matrix(
            tree, _point_radius(u_max, gamma, r), output_type="ndarray"
        )
        i, o = m["i"].astype(np.int64), m["j"].astype(np.int64)
    else:
        i, o = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(f), indexing="ij"))
    d = x[i] - samples[o]
    h = (d * d).sum(1) - r**2
    return B.Rows.make(i, -2 * d, None, None, gamma * h, B.OBSTACLE)


def wall_rows(x, lo, hi, gamma) -> B.Rows:
    """Four rows per robot keeping it inside the box [lo, hi] (each (2,)): the workspace
    shrunk by ``r_wall`` (:func:`mlccst_env.world.inner_box`)."""
    n = len(x)
    i = np.repeat(np.arange(n), 4)
    eye = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    c = np.tile(eye, (n, 1))
    h = np.concatenate([x - lo, hi - x], axis=1).ravel()
    return B.Rows.make(i, c, None, None, gamma * h, B.WALL)


def range_rows(x, edges, r_comm, gamma, margin) -> B.Rows:
    """Range rows for enforced edges (E, 2)."""
    i, j = edges[:, 0], edges[:, 1]
    d = x[i] - x[j]
    h = r_comm**2 - (d * d).sum(1)
    return B.Rows.make(i, 2 * d, j, -2 * d, gamma * h - margin, B.RANGE, np.arange(len(edges)))


def los_rows(
    x, edges, delta_e, samples, gamma, u_max, margin_e, derivative, prune: bool, sample_tree=None
) -> B.Rows:
    """LOS rows for enforced edges (E, 2) with per-edge thickness ``delta_e`` (E,).

    ``margin_e`` (E,) is each edge's constant m_los. Rows for (edge, sample) pairs outside the
    edge's search radius are never built when pruning.
    """
    e_count, f = len(edges), len(samples)
    if e_count == 0 or f == 0:
        return B.Rows.concat([])
    xi, xj = x[edges[:, 0]], x[edges[:, 1]]
    p0, length, _, _ = edge_frames(xi, xj)
    if prune:
        radius = los_search_radius(length, delta_e, u_max, gamma, margin_e, derivative)
        tree = sample_tree if sample_tree is not None else cKDTree(samples)
        finite = np.isfinite(radius)
        r_max = float(radius[finite].max()) if np.any(finite) else 0.0
        m = cKDTree(p0).sparse_distance_matrix(tree, r_max, output_type="ndarray")
        e_idx, o = m["i"].astype(np.int64), m["j"].astype(np.int64)
        keep = m["v"] <= radius[e_idx]
        e_idx, o = e_idx[keep], o[keep]
        if not np.all(finite):  # edges with no finite radius see every sample
            fin = finite[e_idx]
            inf_e = np.flatnonzero(~finite)
            e_idx = np.concatenate([e_idx[fin], np.repeat(inf_e, f)])
            o = np.concatenate([o[fin], np.tile(np.arange(f), len(inf_e))])
    else:
        e_idx, o = (a.ravel() for a in np.meshgrid(np.arange(e_count), np.arange(f), indexing="ij"))
    h, gi, gj = los_barrier(samples[o], xi[e_idx], xj[e_idx], delta_e[e_idx], derivative)
    b = gamma * h - margin_e[e_idx]
    return B.Rows.make(edges[e_idx, 0], -gi, edges[e_idx, 1], -gj, b, B.LOS, e_idx)


# ---------------------------------------------------------------------- the filter's stages
GEOM_TOL = 1e-9


class LegacyFilter:
    """The numpy stages of the filter before the kernels (graph, thickness, exact checks), on
    a :class:`~mlccst_env.shield.MLCCSTFilter`'s data: the kernels' oracle.

    ``params`` merges the filter's world limits and knobs under the names of the 0.1
    ``ShieldParams`` (``r_comm``, ``gamma``, ``r_obs_samples``, ``range_margin``, ...).
    """

    def __init__(self, filt):
        import types

        from mlccst_env.shield.speed import SpeedSet

        self.filt = filt
        lim, prm = filt.limits, filt.params
        self.params = types.SimpleNamespace(**lim.to_dict(), **prm.to_dict(),
                                            r_obs_samples=lim.r_obs_samples,
                                            pair_speed=lim.pair_speed,
                                            range_margin=filt.setup.range_margin)
        self.obstacles = filt.obstacles
        self.samples = filt.samples
        self.workspace = filt.workspace
        self.uses_los = filt.uses_los
        self.delta_floor = filt.setup.delta_floor
        self.speed = SpeedSet(lim.u_max, prm.speed_limit, prm.polygon_sides)
        self.groups = filt.groups
        self._sample_tree = cKDTree(self.samples) if len(self.samples) else None

    def _candidates(self, x):
        import types

        p = self.params
        edges = range_edges(x, p.r_comm)
        if not self.uses_los:
            z = np.zeros(len(edges))
            return types.SimpleNamespace(edges=edges, delta=z + p.delta,
                                         penalised=z.astype(bool))
        occluded = segments_occluded(self.obstacles, x[edges[:, 0]], x[edges[:, 1]])
        edges = edges[~occluded]
        delta, penalised = self._thickness(x, edges)
        return types.SimpleNamespace(edges=edges, delta=delta, penalised=penalised)

    def _thickness(self, x, edges):
        p = self.params
        if len(edges) == 0 or self._sample_tree is None:
            return np.full(len(edges), p.delta), np.zeros(len(edges), dtype=bool)
        xi, xj = x[edges[:, 0]], x[edges[:, 1]]
        cap = p.delta / p.clearance_fraction
        clearance = segment_clearance(self.obstacles, xi, xj, cap=cap, clear=self.uses_los)
        thin = p.clearance_fraction * clearance
        delta = np.clip(thin, self.delta_floor, p.delta)
        penalised = np.zeros(len(edges), dtype=bool)
        clamped = np.flatnonzero(thin < self.delta_floor)
        if len(clamped):
            p0 = 0.5 * (xi[clamped] + xj[clamped])
            reach = np.maximum(0.5 * np.linalg.norm(xj[clamped] - xi[clamped], axis=1),
                               delta[clamped])
            m = cKDTree(p0).sparse_distance_matrix(self._sample_tree, float(reach.max()),
                                                   output_type="ndarray")
            e_idx, o = m["i"].astype(np.int64), m["j"].astype(np.int64)
            keep = m["v"] <= reach[e_idx]
            e_idx, o = clamped[e_idx[keep]], o[keep]
            if len(e_idx):
                h, _, _ = los_barrier(self.samples[o], xi[e_idx], xj[e_idx], delta[e_idx])
                penalised[e_idx[h < 0]] = True
        return delta, penalised

    def _violations(self, x, tree):
        """Bool flags: [collision, obstacle, wall, edges...] at state x (exact geometry)."""
        p = self.params
        close = cKDTree(x).query_pairs(p.r_safe - GEOM_TOL, output_type="ndarray")
        flags = [len(close) > 0]
        if self.obstacles.num_polygons:
            near = distance(self.obstacles, x, cap=p.r_obs) < p.r_obs - GEOM_TOL
            flags.append(bool(np.any(near)))
        else:
            flags.append(False)
        if self.workspace is not None:
            lo, hi = self.workspace[0] + p.r_wall, self.workspace[1] - p.r_wall
            flags.append(bool(np.any((x < lo - GEOM_TOL) | (x > hi + GEOM_TOL))))
        else:
            flags.append(False)
        if len(tree):
            xi, xj = x[tree[:, 0]], x[tree[:, 1]]
            bad = np.linalg.norm(xi - xj, axis=1) > p.r_comm + GEOM_TOL
            if self.uses_los:
                bad |= segments_occluded(self.obstacles, xi, xj)
            flags.extend(bad.tolist())
        return np.array(flags, dtype=bool)

    def _verify(self, x, u, tree):
        """Exact check of x + dt u; halve u until it passes: (step, halvings, failed edges)."""
        p = self.params
        base = self._violations(x, tree[:0])
        base = np.concatenate([base, np.zeros(len(tree), dtype=bool)])
        step = u
        failed = tree[:0]
        for k in range(p.max_backtracks + 1):
            bad = self._violations(x + p.dt * step, tree) & ~base
            if k == 0:
                failed = tree[bad[3:]]
            if not np.any(bad):
                return step, k, failed
            step = 0.5 * step
        return np.zeros_like(u), p.max_backtracks + 1, failed


# ---------------------------------------------------------------------- QP-layer helpers
def speed_nearest(speed, u: np.ndarray) -> np.ndarray:
    """Euclidean projection (N, 2) of each row of u onto the speed set (0.1 ``SpeedSet``)."""
    b = speed.box
    if b is not None:
        return np.clip(u, -b, b)
    out = u.copy()
    outside = np.flatnonzero((u @ speed.normals.T).max(axis=1) > speed.offset)
    if len(outside):
        w = u[outside]
        a = speed.vertices
        ab = np.roll(a, -1, axis=0) - a
        t = np.clip(((w[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1), 0, 1)
        proj = a[None] + t[..., None] * ab[None]  # nearest point on each facet
        k = np.argmin(((w[:, None] - proj) ** 2).sum(-1), axis=1)
        out[outside] = proj[np.arange(len(w)), k]
    return out


def speed_project(speed, u: np.ndarray) -> np.ndarray:
    """A point of the speed set for each row of u: clipped / scaled back radially."""
    b = speed.box
    if b is not None:
        return np.clip(u, -b, b)
    worst = (u @ speed.normals.T).max(axis=1)
    scale = np.where(worst > speed.offset, speed.offset / np.maximum(worst, 1e-300), 1.0)
    return u * scale[:, None]


def speed_excess(speed, u: np.ndarray) -> float:
    """How far the farthest row of u is outside the speed set (0 inside; 0.2 SpeedSet)."""
    b = speed.box
    if b is not None:
        return float(np.max(np.abs(u) - b, initial=0.0))
    return float(np.max(u @ speed.normals.T - speed.offset, initial=0.0))


def facet_pairs(u: np.ndarray, speed, pairs: set | None, spread: int = 1) -> set:
    """The (robot, facet) pairs of ``qp.active_set.solve_projection``'s active set: the
    first set (``pairs`` None) or ``pairs`` grown by the facets u violates."""
    from mlccst_env.shield.qp.active_set import nearest_facets

    if pairs is None:
        fast = np.linalg.norm(u, axis=1) >= speed.offset
        r, f = nearest_facets(u[fast], speed, spread)
        return set(zip(np.flatnonzero(fast)[r].tolist(), f.tolist(), strict=True))
    over = u @ speed.normals.T - speed.offset > 1e-10
    robots = np.flatnonzero(over.any(1))
    r, f = nearest_facets(u[robots], speed, spread)
    worst = np.argmax(u[robots] @ speed.normals.T, axis=1)
    new = set(zip(robots[r].tolist(), f.tolist(), strict=True))
    new |= set(zip(robots.tolist(), worst.tolist(), strict=True))
    return pairs | new


def report_figures(u, u_hat, tree, groups, speed):
    """(|u_i - u_hat_i|^2, each robot's largest change beyond the speed limit, spans per
    subgroup)."""
    dev = ((u - u_hat) ** 2).sum(1)
    change = np.abs(u - speed_nearest(speed, u_hat)).max(1)
    m = int(groups.max()) + 1
    intra = groups[tree[:, 0]] == groups[tree[:, 1]] if len(tree) else np.zeros(0, bool)
    counts = np.bincount(groups[tree[intra, 0]], minlength=m) if len(tree) else np.zeros(m)
    spans = counts == np.bincount(groups, minlength=m) - 1
    return dev, change, spans


# ---------------------------------------------------------------------- env figures
def roadmap_cost_to_go(rm, targets: np.ndarray) -> np.ndarray:
    """Path length (V, T) from every node of the roadmap ``rm`` to every target (inf where
    unreachable): ``Roadmap.cost_to_go``'s numpy code before its kernel (visibility by the
    roadmap's own ``_sees``)."""
    targets = np.asarray(targets, dtype=float)
    v, t = len(rm.nodes), len(targets)
    cost = np.full((v, t), np.inf)
    if v and t:
        gi, gt = np.meshgrid(np.arange(v), np.arange(t), indexing="ij")
        ii, tt = gi.ravel(), gt.ravel()
        vis = rm._sees(rm.nodes[ii], targets[tt], rm.clearance).reshape(v, t)
        last = np.where(vis, np.linalg.norm(rm.nodes[:, None] - targets[None], axis=2),
                        np.inf)  # (V_w, T)
        cost = np.min(rm.dist[:, :, None] + last[None], axis=1)
    return cost


def roadmap_waypoints(rm, x: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Next waypoint (N, 2) for robots ``x`` heading for ``targets`` on the
    :class:`~mlccst_env.world.navigation.Roadmap` ``rm`` (its 0.2 numpy code)."""
    x = np.asarray(x, dtype=float)
    targets = np.asarray(targets, dtype=float)
    out = targets.copy()
    obs = rm.obstacles
    if obs.num_polygons == 0 or len(rm.nodes) == 0:
        return out

    def clear(p, q, c):
        if c > 0:
            return segment_clearance(obs, p, q, cap=c) >= c
        return ~segments_occluded(obs, p, q)

    inside_all = contains(obs, x)
    direct = clear(x, targets, rm.clearance) & ~inside_all
    rest = np.flatnonzero(~direct)
    if len(rest) == 0:
        return out
    uniq, inv = np.unique(targets[rest], axis=0, return_inverse=True)
    ctg = roadmap_cost_to_go(rm, uniq)[:, inv.ravel()].T  # (n, V)
    n, v = len(rest), len(rm.nodes)
    rr = np.repeat(rest, v)
    vv = np.tile(np.arange(v), n)
    inside = inside_all[rest]
    reach = np.linalg.norm(x[rest][:, None] - rm.nodes[None], axis=2) + ctg
    ok_s = clear(x[rr], rm.nodes[vv], rm.clearance).reshape(n, v)
    use = np.where(ok_s & ~inside[:, None], reach, np.inf)
    none = np.flatnonzero(~np.isfinite(use).any(axis=1))
    if len(none):  # pressed against an obstacle: any non-occluded node
        r2, v2 = np.repeat(rest[none], v), np.tile(np.arange(v), len(none))
        ok_l = clear(x[r2], rm.nodes[v2], 0.0).reshape(len(none), v)
        use[none] = np.where(ok_l, reach[none], np.inf)
    best = np.argmin(use, axis=1)
    ok = np.isfinite(use[np.arange(n), best])
    out[rest[ok]] = rm.nodes[best[ok]]
    return out


def build_observations(world, layout) -> np.ndarray:
    """Observations (N, dim) float32 of every robot of ``world`` (the 0.2 numpy code, cKDTree
    k-nearest searches; ``world.waypoints()`` supplies the waypoints)."""
    x = world.positions
    n, k, ko = len(x), layout.neighbours, layout.obstacle_points
    obs = np.zeros((n, layout.dim))
    obs[:, layout.slice("position")] = x
    obs[np.arange(n), layout._start("subgroup") + world.groups] = 1.0
    obs[:, layout.slice("target")] = world.targets - x
    obs[:, layout.slice("waypoint")] = world.waypoints() - x
    kk = min(k, n - 1)
    if kk > 0:
        _, idx = cKDTree(x).query(x, k=kk + 1)
        idx = idx[:, 1:]  # drop self (distinct positions)
        rows = np.zeros((n, k, 5))
        rows[:, :kk, :2] = x[idx] - x[:, None]
        rows[:, :kk, 2] = 1.0
        rows[:, :kk, 3] = world.groups[idx] == world.groups[:, None]
        e = los_edges(world.bodies, world.obstacles, world.limits.r_comm)
        adj = np.zeros((n, n), dtype=bool)
        adj[e[:, 0], e[:, 1]] = adj[e[:, 1], e[:, 0]] = True
        rows[:, :kk, 4] = adj[np.arange(n)[:, None], idx]
        obs[:, layout.slice("neighbours")] = rows.reshape(n, 5 * k)
    samples = world.obstacle_samples
    kp = min(ko, len(samples))
    if kp > 0:
        _, idx = cKDTree(samples).query(x, k=kp)
        idx = idx.reshape(n, kp)
        rows = np.zeros((n, ko, 3))
        rows[:, :kp, :2] = samples[idx] - x[:, None]
        rows[:, :kp, 2] = 1.0
        obs[:, layout.slice("obstacle_points")] = rows.reshape(n, 3 * ko)
    return obs.astype(np.float32)


def team_figures(world):
    """(edges, connected, lambda2, subgroup flags, subgroup lambda2, min robot distance,
    min obstacle distance) of ``world``'s bodies by the numpy graph functions and cKDTree."""
    from mlccst_env import graph

    b = world.bodies
    e = los_edges(b, world.obstacles, world.limits.r_comm)
    n = len(b)
    connected = graph.is_connected(n, e)
    lam = graph.algebraic_connectivity(n, e)
    flags, sub_lam = graph.subgroup_connectivity(world.groups, e)
    if n >= 2:
        d, _ = cKDTree(b).query(b, k=2)
        min_robot = float(d[:, 1].min())
    else:
        min_robot = np.inf
    min_obs = float(distance(world.obstacles, b).min()) if world.obstacles.num_polygons \
        else np.inf
    return e, connected, lam, flags, sub_lam, min_robot, min_obs


def greedy_accept(cand: np.ndarray, pool: np.ndarray, need: int, min_dist: float) -> np.ndarray:
    """Indices of the candidates accepted in order (the 0.2 start sampler's loop)."""
    got: list[int] = []
    for c in range(len(cand)):
        placed = np.concatenate([pool, cand[got]]) if got else pool
        if len(placed) == 0 or np.min(np.linalg.norm(placed - cand[c], axis=1)) >= min_dist:
            got.append(c)
            if len(got) == need:
                break
    return np.array(got, dtype=np.int64)


def held_edge_features(x, edges, h, r_comm, step=1.0):
    """The held-edge observation block (N, h, 4), one robot and one edge at a time."""
    n = len(x)
    out = np.zeros((n, h, 4), dtype=np.float32)
    for i in range(n):
        rows = []
        for a, b in np.asarray(edges).reshape(-1, 2).tolist():
            if i in (a, b):
                j = b if a == i else a
                d = x[j] - x[i]
                rows.append((r_comm - float(np.hypot(*d)), j, d))
        rows.sort(key=lambda r: (r[0], r[1]))
        for k, (margin, _, d) in enumerate(rows[:h]):
            out[i, k] = (d[0], d[1], min(max(margin / step, -10.0), 10.0), 1.0)
    return out


def subgroup_neighbour_features(x, groups, los_edges_, k_own, k_other):
    """The two subgroup neighbour blocks, one robot and one candidate at a time."""
    n = len(x)
    los = {tuple(e) for e in np.asarray(los_edges_).reshape(-1, 2).tolist()}
    blocks = []
    for k, same in ((k_own, True), (k_other, False)):
        out = np.zeros((n, k, 5), dtype=np.float32)
        for i in range(n):
            cand = sorted((float(np.sum((x[j] - x[i]) ** 2)), j) for j in range(n)
                          if j != i and (groups[j] == groups[i]) == same)
            for r, (_, j) in enumerate(cand[:k]):
                d = x[j] - x[i]
                seen = (min(i, j), max(i, j)) in los
                out[i, r] = (d[0], d[1], 1.0, float(same), float(seen))
        blocks.append(out)
    return blocks[0], blocks[1]


def configuration_scores(x, rows, cands, groups, obs, r_link):
    """Components of the LOS graph plus each subgroup's surplus components, per candidate
    configuration, by the numpy LOS graph and scipy's connected components."""
    from scipy.sparse.csgraph import connected_components

    def comps(n, e):
        if n == 0:
            return 0
        m = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)) if len(e) \
            else coo_matrix((n, n))
        return connected_components(m, directed=False)[0]

    out = []
    for c in range(len(cands)):
        y = np.array(x, dtype=float)
        y[rows] = cands[c]
        e = los_edges(y, obs, r_link)
        score = comps(len(y), e)
        for g in np.unique(groups):
            idx = np.flatnonzero(groups == g)
            local = -np.ones(len(y), dtype=int)
            local[idx] = np.arange(len(idx))
            inside = e[(groups[e[:, 0]] == g) & (groups[e[:, 1]] == g)] if len(e) else e
            score += comps(len(idx), local[inside] if len(inside) else inside) - 1
        out.append(score)
    return np.array(out, dtype=np.int64)


def team_min_distance(x) -> float:
    """Smallest pairwise distance of points (n, 2), all pairs (inf for n < 2)."""
    x = np.asarray(x, dtype=float)
    if len(x) < 2:
        return np.inf
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    return float(d[np.triu_indices(len(x), 1)].min())


def task_command(x, targets, waypoints, groups, rz, edges, k_p, k_c, u_max):
    """``TaskPolicy.command`` as numpy computed it before ``kernels.task_command``: the pull
    toward the waypoint (``k_p`` times the offset at the target, else full speed), LOS
    consensus within the rendezvous subgroups (``rz`` (M,) bool) by ``np.add.at``, the
    saturation of ``world.limits.saturate``."""
    to_wp, to_target = waypoints - x, targets - x
    at_target = np.linalg.norm(to_wp - to_target, axis=1) < 1e-9
    d = np.linalg.norm(to_wp, axis=1, keepdims=True)
    full = u_max * to_wp / np.maximum(d, 1e-12)
    u = np.where(at_target[:, None], k_p * to_wp, full)
    rzr = rz[groups]
    e = np.asarray(edges).reshape(-1, 2)
    if len(e):
        same = (groups[e[:, 0]] == groups[e[:, 1]]) & rzr[e[:, 0]]
        i, j = e[same, 0], e[same, 1]
        cons = np.zeros_like(x)
        np.add.at(cons, i, x[j] - x[i])
        np.add.at(cons, j, x[i] - x[j])
        u = u + k_c * cons
    norm = np.linalg.norm(u, axis=-1, keepdims=True)
    return u * np.minimum(1.0, u_max / np.maximum(norm, 1e-300))


def escape_chain_targets(x, d, groups, m, chain, base, mode, hub, offsets, edges):
    """``EscapePolicy._targets``' numpy form (before ``kernels.chain_targets``): the kept slots
    ``base`` with the chain's robots sent along it by ``mode`` (``ESCAPE_MODES``' name)."""
    from mlccst_env.agents.escape import chain_parents

    g = np.asarray(groups)
    me = np.arange(len(g))
    out = base.copy()
    if mode == "hub":
        out[chain] = hub
    elif mode == "scatter":
        out[chain] += offsets[chain]
    elif mode == "team":
        top = int(np.argmin(np.linalg.norm(x - hub, axis=1)))
        parent = chain_parents(edges, np.zeros_like(g), np.full_like(g, top))
        follow = chain & (me != top)
        out[follow] = x[parent[follow]]
        out[top] = hub
    else:  # "follow", "hub_follow": a chain per subgroup toward its leader
        order = np.lexsort((d, g))  # by subgroup, nearest the region first
        first = np.searchsorted(g[order], np.arange(m))
        leader = order[first][g]  # (N,) the leader of each robot's subgroup
        follow = chain & (leader != me)
        parent = chain_parents(edges, g, leader)
        out[follow] = x[parent[follow]]
        if mode == "hub_follow":
            out[chain & (leader == me)] = hub
    return out
