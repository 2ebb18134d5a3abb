"""Compiled kernels of the tree stage, the QP layer and the report against numpy oracles
(``tests/oracles.py``, the package's pre-kernel numpy code): signed distance, tree weights
and the subgroup-first spanning tree, the speed set's projections, row residuals, the dense
daqp working-set problem, the facet active set and the report's figures."""

from __future__ import annotations

import numpy as np
import oracles as O
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from mlccst_env import kernels as K
from mlccst_env.geometry import Obstacles
from mlccst_env.scenarios import load_scenario
from mlccst_env.shield import MLCCSTFilter
from mlccst_env.shield.barriers import Rows
from mlccst_env.shield.qp.assembly import ROW_TIGHTENING, facet_rows, row_matrix, row_rhs
from mlccst_env.shield.speed import SpeedSet

TOL = {"rtol": 1e-12, "atol": 1e-12}


@pytest.mark.parametrize("cap", [np.inf, 0.3, 0.0])
def test_signed_distance_matches_oracle(cap):
    obs = load_scenario("paper").obstacles
    rng = np.random.default_rng(0)
    lo, hi = obs.vertices.min(0), obs.vertices.max(0)
    x = np.concatenate([rng.uniform(lo - 0.5, hi + 0.5, (500, 2)), obs.vertices])
    got = K.signed_distance(x, K.prepare_obstacles(obs), cap)
    want = O.signed_distance(obs, x, cap)
    np.testing.assert_array_equal(got, want)
    inside = O.contains(obs, x)
    assert inside.any() and (~inside).any()
    assert (got[inside] <= 0).all() and (got[~inside] >= 0).all()


def test_signed_distance_without_obstacles_is_the_cap():
    x = np.array([[0.0, 0.0], [3.0, 1.0]])
    packed = K.prepare_obstacles(Obstacles.empty())
    np.testing.assert_array_equal(K.signed_distance(x, packed, 0.5),
                                  O.signed_distance(Obstacles.empty(), x, 0.5))


# ---------------------------------------------------------------------- tree stage
@pytest.mark.parametrize(("scenario", "n"), [("paper", 40), ("scale", 64), ("paper", 8)])
@pytest.mark.parametrize("seed", range(3))
def test_tree_weights_and_spanning_tree_match_oracle(scenario, n, seed):
    sc = load_scenario(scenario, num_robots=n)
    filt = MLCCSTFilter.from_scenario(sc)
    setup, lim = filt.setup, filt.limits
    rng = np.random.default_rng(seed)
    x = sc.sample_positions(rng)
    u_hat = rng.normal(0, lim.u_max, x.shape)
    edges = O.los_edges(x, sc.obstacles, lim.r_comm)
    delta = rng.uniform(0.5, 1.0, len(edges)) * filt.params.delta
    for los in (False, True):
        got = K.tree_weights(x, u_hat, edges, delta, lim.r_comm, filt.params.gamma,
                             setup.sample_mean, setup.sample_cov, los)
        want = O.connectivity_weights(x, u_hat, edges, lim.r_comm, filt.params.gamma)
        if los:
            want = want + O.los_weights(x, u_hat, edges, delta, setup.sample_mean,
                                        setup.sample_cov, filt.params.gamma)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
    penalised = rng.random(len(edges)) < 0.2
    groups = np.asarray(sc.groups)
    for w in (got, np.round(got, 1), np.zeros(len(edges))):  # ties broken by edge order
        tree, idx = K.spanning_tree(n, edges, groups, w, penalised)
        np.testing.assert_array_equal(tree, O.spanning_tree(n, edges, groups, w, penalised))
        np.testing.assert_array_equal(np.sort(edges[idx], axis=1), tree)


def test_spanning_tree_forests_and_tiny_inputs():
    groups = np.zeros(5, dtype=np.int64)
    none = np.zeros((0, 2), dtype=np.int64)
    tree, idx = K.spanning_tree(5, none, groups, np.zeros(0), np.zeros(0, dtype=bool))
    assert tree.shape == (0, 2) and idx.shape == (0,)
    edges = np.array([[0, 1], [3, 4], [1, 2]], dtype=np.int64)  # two components
    w = np.array([1.0, 2.0, 3.0])
    tree, idx = K.spanning_tree(5, edges, groups, w, np.zeros(3, dtype=bool))
    np.testing.assert_array_equal(tree, O.spanning_tree(5, edges, groups, w, np.zeros(3, bool)))
    assert len(tree) == 3
    tree, _ = K.spanning_tree(1, none, groups[:1], np.zeros(0), np.zeros(0, dtype=bool))
    assert len(tree) == 0


def test_spanning_tree_is_subgroup_first():
    """A heavy cross edge loses to a light intra-subgroup one; a penalised intra edge loses
    to an unpenalised intra edge whatever the weights."""
    edges = np.array([[0, 1], [0, 2], [1, 2], [2, 3]], dtype=np.int64)
    groups = np.array([0, 0, 1, 1])
    w = np.array([0.1, 9.0, 8.0, 0.2])
    pen = np.array([False, False, False, False])
    tree, _ = K.spanning_tree(4, edges, groups, w, pen)
    assert tree.tolist() == [[0, 1], [0, 2], [2, 3]]
    edges = np.array([[0, 1], [1, 2], [0, 2]], dtype=np.int64)
    pen = np.array([True, False, False])
    tree, _ = K.spanning_tree(3, edges, np.zeros(3, dtype=np.int64), np.array([9.0, 0.1, 0.2]),
                              pen)
    assert tree.tolist() == [[0, 2], [1, 2]]


# ---------------------------------------------------------------------- QP layer
SPEEDS = [SpeedSet(0.6, "box", 4), SpeedSet(0.6, "polygon", 8), SpeedSet(1.3, "polygon", 16)]


def controls(rng, u_max, n=200):
    u = rng.normal(0, u_max, (n, 2))
    ang = rng.uniform(0, 2 * np.pi, 20)
    ring = u_max * np.stack([np.cos(ang), np.sin(ang)], 1)
    return np.concatenate([u, 3 * u, ring, 0.999 * ring, np.zeros((2, 2))])


@pytest.mark.parametrize("speed", SPEEDS, ids=["box", "oct", "poly16"])
def test_speed_projections_match_oracle(speed):
    u = controls(np.random.default_rng(1), speed.u_max)
    box_w, verts = K.speed_args(speed)
    np.testing.assert_allclose(K.speed_nearest(u, box_w, verts, speed.normals, speed.offset),
                               O.speed_nearest(speed, u), **TOL)
    np.testing.assert_allclose(K.speed_project(u, box_w, speed.normals, speed.offset),
                               O.speed_project(speed, u), **TOL)
    np.testing.assert_allclose(speed.nearest(u), O.speed_nearest(speed, u), **TOL)
    np.testing.assert_allclose(speed.project(u), O.speed_project(speed, u), **TOL)
    assert speed.excess(speed.nearest(u)) <= 1e-12 < speed.excess(3 * u)
    assert speed.excess(3 * u) == pytest.approx(O.speed_excess(speed, 3 * u), abs=1e-15)


def random_rows(rng, n, r):
    i = rng.integers(0, n, r)
    j = np.where(rng.random(r) < 0.6, rng.integers(0, n, r), -1)
    j = np.where(j == i, -1, j)
    ci = rng.normal(size=(r, 2))
    cj = np.where((j >= 0)[:, None], rng.normal(size=(r, 2)), 0.0)
    return Rows(i, ci, j, cj, rng.normal(size=r), np.zeros(r, dtype=np.int8),
                np.full(r, -1, dtype=np.int64))


@pytest.mark.parametrize("speed", SPEEDS[:2], ids=["box", "oct"])
def test_screen_rows_and_qp_check_match_oracle(speed):
    """Working-set screening and the post-solve check against Rows.residual / row_scale and
    SpeedSet.excess."""
    rng = np.random.default_rng(2)
    n = 12
    rows = random_rows(rng, n, 60)
    box_w, _ = K.speed_args(speed)
    for spread in (0.2, 1.0, 3.0):
        u = rng.normal(0, spread * speed.u_max, (n, 2))
        scale = 1.0 / np.maximum(np.sqrt((rows.ci**2).sum(1) + (rows.cj**2).sum(1)), 1e-12)
        res = rows.residual(u) * scale
        for screen in (0.02, 0.5):
            np.testing.assert_array_equal(
                K.screen_rows(rows.i, rows.ci, rows.j, rows.cj, rows.b, u, screen), res < screen)
        work = rng.random(60) < 0.5
        before = work.copy()
        new, viol = K.qp_check(rows.i, rows.ci, rows.j, rows.cj, rows.b, u, work, 1e-7, box_w,
                               speed.normals, speed.offset)
        bad = res < -1e-7
        np.testing.assert_array_equal(work, before | bad)  # violated rows joined, in place
        assert new == bool((bad & ~before).any())
        want = max(float(-res.min()), O.speed_excess(speed, u))
        assert viol == pytest.approx(want, rel=1e-12, abs=1e-15)
        assert speed.excess(u) == pytest.approx(O.speed_excess(speed, u), abs=1e-15)


def test_los_margins_match_the_formula():
    delta = np.random.default_rng(0).uniform(0.01, 0.05, 50)
    want = np.minimum(0.5 * (0.033 * 0.4 / delta) ** 2, 0.3)
    np.testing.assert_array_equal(K.los_margins(delta, 0.5, 0.033 * 0.4, 0.3), want)


def test_row_components_match_connected_components():
    rng = np.random.default_rng(2)
    n = 12
    rows = random_rows(rng, n, 60)
    for frac in (0.05, 0.15, 0.3, 1.0):  # from many small blocks to one
        work = rng.random(60) < frac
        robots, start, local, row_block = K.row_components(rows.i, rows.j, work, n, 1)
        want = np.unique(np.concatenate([rows.i[work], rows.j[work][rows.j[work] >= 0]]))
        np.testing.assert_array_equal(np.sort(robots), want)
        assert (np.delete(local, robots) == -1).all()
        # oracle blocks: scipy's connected components of the working rows' robot graph
        two = work & (rows.j >= 0)
        _, label = connected_components(coo_matrix(
            (np.ones(two.sum()), (rows.i[two], rows.j[two])), shape=(n, n)), directed=False)
        blocks = [robots[start[c]:start[c + 1]] for c in range(len(start) - 1)]
        assert [b.min() for b in blocks] == sorted(b.min() for b in blocks)
        for c, b in enumerate(blocks):
            assert (np.diff(b) > 0).all() and (local[b] == np.arange(len(b))).all()
            assert len(np.unique(label[b])) == 1  # one component per block
            assert set(np.flatnonzero(np.isin(label, label[b[0]]))) >= set(b)
            assert (row_block[work & np.isin(rows.i, b)] == c).all()
        assert len({int(label[b[0]]) for b in blocks}) == len(blocks)
        assert (row_block[~work] == -1).all()
        # packed: whole blocks, in order, at most `batch` robots unless one block is bigger
        for batch in (3, 5, n):
            r2, s2, l2, rb2 = K.row_components(rows.i, rows.j, work, n, batch)
            packs = [r2[s2[c]:s2[c + 1]] for c in range(len(s2) - 1)]
            np.testing.assert_array_equal(np.sort(r2), np.sort(robots))
            for c, pack in enumerate(packs):
                whole = [b for b in blocks if np.isin(b, pack).any()]
                assert sum(len(b) for b in whole) == len(pack)  # no block split
                assert len(pack) <= batch or len(whole) == 1
                assert (np.diff(pack) > 0).all()
                assert (l2[pack] == np.arange(len(pack))).all()
                assert (rb2[work & np.isin(rows.i, pack)] == c).all()
            if batch == n:
                assert len(packs) == (1 if blocks else 0)


@pytest.mark.parametrize("speed", SPEEDS[:2], ids=["box", "oct"])
def test_dense_problem_matches_assembly(speed):
    """The compiled daqp problem is qp.assembly's (unit rows, tightening, facets) on the
    working robots, with the simple bounds first."""
    rng = np.random.default_rng(3)
    n = 10
    rows = random_rows(rng, n, 40)
    work = rng.random(40) < 0.5
    robots, _, local, _ = K.row_components(rows.i, rows.j, work, n, n)
    local = np.full(n, -1)
    local[np.sort(robots)] = np.arange(len(robots))  # all working robots as one problem
    robots = np.sort(robots)
    k = len(robots)
    sub = rows.select(work)
    j_local = np.where(sub.j >= 0, local[np.maximum(sub.j, 0)], -1)
    sub = Rows(local[sub.i], sub.ci, j_local, sub.cj, sub.b, sub.kind, sub.edge)
    fr = np.array([0, 0, k - 1], dtype=np.int64)
    ff = np.array([1, 2, 3], dtype=np.int64)
    bound = speed.u_max
    A, bu, bl = K.dense_problem(rows.i, rows.ci, rows.j, rows.cj, rows.b, work, local, k, fr, ff,
                                speed.normals, speed.offset, bound, ROW_TIGHTENING)
    g_facets, h_facets = facet_rows(fr, ff, k, speed, False)
    np.testing.assert_allclose(A, np.vstack([row_matrix(sub, k, False), g_facets]), **TOL)
    np.testing.assert_allclose(bu, np.concatenate([np.full(2 * k, bound), row_rhs(sub),
                                                   h_facets]), **TOL)
    np.testing.assert_array_equal(bl[: 2 * k], -bound)
    assert (bl[2 * k:] <= -1e29).all()


@pytest.mark.parametrize("sides", [8, 16])
def test_facet_update_matches_the_active_set(sides):
    speed = SpeedSet(0.6, "polygon", sides)
    rng = np.random.default_rng(sides)
    u = controls(rng, speed.u_max, 60)
    none = np.zeros(0, dtype=np.int64)
    fr, ff, _ = K.facet_update(u, none, none, speed.normals, speed.offset, 1, True)
    pairs = set(zip(fr.tolist(), ff.tolist(), strict=True))
    assert len(pairs) == len(fr)  # no duplicates
    assert pairs == O.facet_pairs(u, speed, None)
    for scale in (1.2, 0.9, 2.0):  # grow by the facets a (perturbed) solution violates
        v = scale * u + rng.normal(0, 0.05, u.shape)
        fr2, ff2, added = K.facet_update(v, fr, ff, speed.normals, speed.offset, 1, False)
        grown = set(zip(fr2.tolist(), ff2.tolist(), strict=True))
        assert len(grown) == len(fr2)
        assert grown == O.facet_pairs(v, speed, pairs)
        assert added == (grown != pairs)
        assert (fr2[: len(fr)] == fr).all()  # existing pairs kept, in order
        fr, ff, pairs = fr2, ff2, grown
    inside = 0.5 * speed.nearest(u)
    _, _, added = K.facet_update(inside, fr, ff, speed.normals, speed.offset, 1, False)
    assert not added


@pytest.mark.parametrize("speed", SPEEDS[:2], ids=["box", "oct"])
def test_report_figures_match_oracle(speed):
    rng = np.random.default_rng(4)
    n = 12
    groups = np.repeat(np.arange(3), 4)
    u_hat = rng.normal(0, speed.u_max, (n, 2))
    u = speed.nearest(u_hat + rng.normal(0, 0.1, u_hat.shape))
    u[:3] = O.speed_nearest(speed, u_hat[:3])  # three robots only speed-limited: not corrected
    sizes = np.bincount(groups)
    for tree in (np.array([[0, 1], [1, 2], [2, 3], [4, 5], [5, 6], [3, 4], [8, 9]]),
                 np.zeros((0, 2), dtype=np.int64)):
        tree = tree.astype(np.int64)
        box_w, _ = K.speed_args(speed)
        dev, mean, change, spans = K.report_figures(u, u_hat, tree, groups, sizes, box_w,
                                                    speed.vertices, speed.normals, speed.offset)
        assert mean == pytest.approx(dev.mean(), rel=1e-15)
        w_dev, w_change, w_spans = O.report_figures(u, u_hat, tree, groups, speed)
        np.testing.assert_allclose(dev, w_dev, **TOL)
        np.testing.assert_allclose(change, w_change, rtol=0, atol=1e-15)
        same = np.flatnonzero(change <= 1e-6).tolist()
        assert change.shape == (n,) and same[:3] == [0, 1, 2] and len(same) < n
        np.testing.assert_array_equal(spans, w_spans)
    assert spans.tolist() == [False, False, False]


@pytest.mark.parametrize("speed_limit", ["polygon", "box"])
@pytest.mark.parametrize(("scenario", "n"), [("paper", 40), ("scale", 64)])
def test_daqp_working_set_equals_the_full_qp(speed_limit, scenario, n):
    """The compiled working-set path (daqp called directly) returns the full QP's solution,
    solved by qpsolvers with a different backend on every row and every facet."""
    from mlccst_env.shield.candidates import candidate_graph
    from mlccst_env.shield.motion import RobotState
    from mlccst_env.shield.qp.active_set import solve_active_set, solve_projection
    from mlccst_env.shield.rows import problem_rows
    from mlccst_env.shield.tree import select_tree
    from mlccst_env.shield.verify import check_state

    sc = load_scenario(scenario, num_robots=n)
    filt = MLCCSTFilter.from_scenario(sc, speed_limit=speed_limit)
    rng = np.random.default_rng(5)
    solved = 0
    for _ in range(4):
        x = sc.sample_positions(rng)
        u_hat = rng.normal(0, 2 * filt.limits.u_max, x.shape)  # many at the speed limit
        graph = candidate_graph(x, filt.setup)
        tree, _ = select_tree(x, u_hat, graph, filt.groups, filt.setup)
        state = RobotState.of(x, None, filt.dynamics)
        base = check_state(x, tree[:0], filt.setup)
        rows = problem_rows(state, tree, graph.thickness_of(tree), filt.setup, base).rows
        fast = solve_active_set(u_hat, rows, filt.speed, "daqp")
        full = solve_projection(u_hat, rows, filt.speed, "clarabel")
        assert fast.found and full.found
        np.testing.assert_allclose(fast.u, full.u, atol=2e-5)
        solved += int(np.abs(fast.u - filt.speed.nearest(u_hat)).max() > 1e-6)
    assert solved  # some rows were active, not only the speed limit
