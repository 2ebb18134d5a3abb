"""Shield numerics: ellipsoid, barrier rows, weights, tree, each against a reference."""

import itertools

import numpy as np
import oracles as O
import pytest
from oracles import los_weights
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree

from mlccst_env.graph import is_connected, subgraph_edges
from mlccst_env.shield.ellipsoid import ellipsoid_matrix, los_barrier
from mlccst_env.shield.speed import SpeedSet
from mlccst_env.shield.tree import spanning_tree


def khachiyan_mvee(points, tol=1e-10, max_iter=200000):
    """Minimum-volume enclosing ellipsoid {x: (x-c)^T A (x-c) <= 1} (Khachiyan / Todd)."""
    n, d = points.shape
    q = np.vstack([points.T, np.ones(n)])
    u = np.full(n, 1.0 / n)
    for _ in range(max_iter):
        x = q @ np.diag(u) @ q.T
        m = np.einsum("ij,ji->i", q.T @ np.linalg.inv(x), q)
        j = int(np.argmax(m))
        step = (m[j] - d - 1.0) / ((d + 1.0) * (m[j] - 1.0))
        new = (1 - step) * u
        new[j] += step
        if np.linalg.norm(new - u) < tol:
            u = new
            break
        u = new
    c = points.T @ u
    a = np.linalg.inv(points.T @ np.diag(u) @ points - np.outer(c, c)) / d
    return a, c


@pytest.mark.parametrize("seed", range(8))
def test_closed_form_q_is_the_mvee_of_the_papers_points(seed):
    rng = np.random.default_rng(seed)
    xi, xj = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
    delta = float(rng.uniform(0.02, 0.2))
    p0 = 0.5 * (xi + xj)
    e = (xj - xi) / np.linalg.norm(xj - xi)
    ep = np.array([-e[1], e[0]])
    pts = np.array([xi, xj, p0 + delta * ep, p0 - delta * ep])
    a, c = khachiyan_mvee(pts)
    q = ellipsoid_matrix(xi[None], xj[None], delta)[0]
    np.testing.assert_allclose(c, p0, atol=1e-6)
    np.testing.assert_allclose(q, a, rtol=1e-6, atol=1e-6 * np.abs(a).max())


def _fd(h_of, x, u, eps=1e-6):
    return (h_of(x + eps * u) - h_of(x - eps * u)) / (2 * eps)


def test_every_barrier_row_is_the_time_derivative_of_its_h():
    rng = np.random.default_rng(0)
    n, gamma = 6, 3.0
    x = rng.uniform(-1, 1, (n, 2))
    u = rng.uniform(-0.3, 0.3, (n, 2))
    samples = rng.uniform(-1, 1, (9, 2))
    ws = np.array([[-2.0, -2.0], [2.0, 2.0]])
    edges = np.array([[0, 1], [2, 4], [3, 5]])

    def check(rows, h_fn):  # row: -(dh/dt) <= gamma h - m  <=>  b - lhs = dh/dt + gamma h - m
        m = gamma * h_fn(x) - rows.b
        np.testing.assert_allclose(rows.residual(u), _fd(h_fn, x, u) + gamma * h_fn(x) - m,
                                   rtol=1e-6, atol=1e-7)

    safety = O.safety_rows(x, 0.1, gamma, 0.2, prune=False)
    check(safety, lambda y: ((y[safety.i] - y[safety.j]) ** 2).sum(1) - 0.01)
    obst = O.obstacle_rows(x, samples, 0.1, gamma, 0.2, prune=False)
    o_of = np.tile(np.arange(len(samples)), n)
    check(obst, lambda y: ((y[obst.i] - samples[o_of]) ** 2).sum(1) - 0.01)
    walls = O.wall_rows(x, ws[0] + 0.05, ws[1] - 0.05, gamma)
    check(walls, lambda y: np.concatenate([y - ws[0] - 0.05, ws[1] - 0.05 - y], 1).ravel())
    rng_rows = O.range_rows(x, edges, 1.5, gamma, margin=0.01)
    check(rng_rows, lambda y: 1.5**2 - ((y[edges[:, 0]] - y[edges[:, 1]]) ** 2).sum(1))
    delta = np.array([0.05, 0.1, 0.2])
    los = O.los_rows(x, edges, delta, samples, gamma, 0.2, np.zeros(3), "exact", prune=False)

    def h_los(y):
        xo = samples[np.tile(np.arange(9), 3)]
        return los_barrier(xo, y[los.i], y[los.j], delta[los.edge])[0]

    check(los, h_los)


def test_paper_los_row_drops_the_motion_of_q():
    """The paper's row equals the exact one when the endpoints move together (Q constant)."""
    rng = np.random.default_rng(1)
    xo, xi, xj = (rng.uniform(-1, 1, (20, 2)) for _ in range(3))
    _, gi_p, gj_p = los_barrier(xo, xi, xj, 0.1, "paper")
    _, gi_e, gj_e = los_barrier(xo, xi, xj, 0.1, "exact")
    v = rng.uniform(-1, 1, (20, 2))  # translation: u_i = u_j = v
    np.testing.assert_allclose(((gi_p + gj_p) * v).sum(1), ((gi_e + gj_e) * v).sum(1), atol=1e-9)
    assert not np.allclose(gi_p, gi_e)


def test_los_weight_closed_form_equals_mean_over_samples():
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (5, 2))
    u = rng.uniform(-0.2, 0.2, (5, 2))
    samples = rng.uniform(-1, 1, (50, 2))
    edges = np.array([[0, 1], [1, 3], [2, 4]])
    delta = np.array([0.05, 0.1, 0.07])
    w = los_weights(x, u, edges, delta, samples.mean(0), np.cov(samples.T, bias=True), 2.0)
    for k, (i, j) in enumerate(edges):
        h, gi, gj = los_barrier(samples, np.tile(x[i], (50, 1)), np.tile(x[j], (50, 1)),
                                delta[k], "paper")
        ref = np.mean((gi * u[i]).sum(1) + (gj * u[j]).sum(1) + 2.0 * h)
        assert w[k] == pytest.approx(ref, rel=1e-9, abs=1e-9)


# --------------------------------------------------------------------------- tree
def _spans_subgroups(tree, groups):
    return all(
        is_connected(*subgraph_edges(tree, np.flatnonzero(groups == g))[::-1])
        for g in np.unique(groups)
    )


def _random_graph(rng, n, p):
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < p])
    return pairs.reshape(-1, 2)


@pytest.mark.parametrize("seed", range(40))
def test_tree_spans_every_connected_subgroup_and_is_optimal(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 7))
    groups = np.sort(rng.integers(0, int(rng.integers(1, 4)), n))
    groups = np.unique(groups, return_inverse=True)[1]
    while True:  # a random graph, connected and with every subgroup's induced graph connected
        edges = _random_graph(rng, n, 0.6)
        if len(edges) and is_connected(n, edges) and all(
                is_connected(*subgraph_edges(edges, np.flatnonzero(groups == g))[::-1])
                for g in np.unique(groups)):
            break
    w = rng.uniform(-10, 10, len(edges))
    w[rng.random(len(edges)) < 0.2] = 0.0  # explicit zeros: csgraph would drop them
    pen = rng.random(len(edges)) < 0.25
    tree = spanning_tree(n, edges, groups, w, pen)
    assert len(tree) == n - 1 and is_connected(n, tree)
    assert _spans_subgroups(tree, groups)
    # brute force: best total of (w - BIG * penalised) among trees that span the subgroups
    big = 1e6
    score = dict(zip(map(tuple, edges), w - big * pen, strict=True))
    best = -np.inf
    for combo in itertools.combinations(range(len(edges)), n - 1):
        t = edges[list(combo)]
        if is_connected(n, t) and _spans_subgroups(t, groups):
            best = max(best, sum(score[tuple(e)] for e in t))
    got = sum(score[tuple(e)] for e in tree)
    assert got == pytest.approx(best, abs=1e-6)


@pytest.mark.parametrize("seed", range(10))
def test_tree_keeps_each_subgroup_forest_maximal_when_no_tree_spans_them(seed):
    """A subgroup whose induced LOS graph is disconnected cannot be spanned by any tree; the
    subgroup-first order still keeps as many intra-subgroup edges as its graph allows
    (n_g - components_g), and the tree spans the team."""
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(100 + seed)
    n = 6
    groups = np.array([0, 0, 0, 1, 1, 1])
    while True:
        edges = _random_graph(rng, n, 0.5)
        intra0 = subgraph_edges(edges, np.flatnonzero(groups == 0))
        if len(edges) and is_connected(n, edges) and not is_connected(*intra0[::-1]):
            break
    w = rng.uniform(-10, 10, len(edges))
    tree = spanning_tree(n, edges, groups, w, np.zeros(len(edges), dtype=bool))
    assert len(tree) == n - 1 and is_connected(n, tree)
    for g in (0, 1):
        members = np.flatnonzero(groups == g)
        sub = edges[np.isin(edges, members).all(1)]
        local = {v: k for k, v in enumerate(members)}
        m = coo_matrix((np.ones(len(sub)), ([local[a] for a in sub[:, 0]],
                                            [local[b] for b in sub[:, 1]])),
                       shape=(len(members), len(members)))
        comps = connected_components(m, directed=False)[0]
        kept = int(np.isin(tree, members).all(1).sum())
        assert kept == len(members) - comps


def test_scipy_mst_drops_zero_weights_but_our_tree_does_not():
    edges = np.array([[0, 1], [1, 2]])
    w = np.array([0.0, 0.0])
    g = coo_matrix((w, (edges[:, 0], edges[:, 1])), shape=(3, 3)).tocsr()
    assert minimum_spanning_tree(g).nnz == 0  # the trap the issue warns about
    tree = spanning_tree(3, edges, np.zeros(3, dtype=int), w, np.zeros(2, dtype=bool))
    np.testing.assert_array_equal(tree, edges)


def test_negative_intra_weights_still_come_first():
    """The paper's lambda * w inverts negative weights; the lexicographic order does not."""
    # 0,1 in group 0; 2 in group 1. Edge (0,1) is intra with a very negative weight.
    edges = np.array([[0, 1], [0, 2], [1, 2]])
    w = np.array([-50.0, 10.0, 10.0])
    tree = spanning_tree(3, edges, np.array([0, 0, 1]), w, np.zeros(3, dtype=bool))
    assert [0, 1] in tree.tolist()


# --------------------------------------------------------------------------- pruning
def test_speed_set_support_matches_vertices_and_projection_lands_inside():
    rng = np.random.default_rng(0)
    for kind in ("box", "polygon"):
        s = SpeedSet(0.2, kind, 12)
        c = rng.normal(size=(50, 2))
        np.testing.assert_allclose(s.support(c), (c @ s.vertices.T).max(1))
        u = s.project(rng.normal(size=(50, 2)))
        assert np.all(np.linalg.norm(u, axis=1) <= 0.2 + 1e-12)
