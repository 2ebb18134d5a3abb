"""Compiled kernels (mlccst_env.kernels) against their numpy oracles.

Oracles are numpy code: the package's own (``geometry.Obstacles``, ``graph.range_edges``,
cKDTree searches, ``shield.barriers`` row builders) and the filter's numpy stages from before
the kernels, kept in ``tests/oracles.py`` (``LegacyFilter._candidates`` / ``_thickness`` /
``_violations`` / ``_verify``). Booleans and index sets must agree exactly;
floats to 1e-12 (the kernels evaluate the oracle's operations in its order, so most agree to
the last bit). Inputs: random states of several scenarios and sizes, and degenerate ones
(touching, collinear overlap, segments inside polygons, points on boundaries, zero-length
segments, no obstacles, N = 0, 1, 2, coincident robots).
"""

from __future__ import annotations

import numpy as np
import oracles as O
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import GEOM_TOL, LegacyFilter, los_edges, range_edges
from scipy.spatial import cKDTree

from mlccst_env import kernels as K
from mlccst_env.geometry import Obstacles, box
from mlccst_env.kernels import _cache
from mlccst_env.scenarios import load_scenario
from mlccst_env.shield import MLCCSTFilter
from mlccst_env.shield import barriers as B

TOL = {"rtol": 1e-12, "atol": 1e-12}


def star(rng, center, n=7):
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = rng.uniform(0.2, 0.6, n)
    return center + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


def obstacle_sets():
    rng = np.random.default_rng(7)
    split_box = np.array([[0, 0], [0.5, 0], [1, 0], [1, 1], [0, 1]], dtype=float)  # collinear
    return {
        "empty": Obstacles.empty(),
        "unit_box": Obstacles.from_polygons([box((0, 0), (1, 1))]),
        "split_box_triangle": Obstacles.from_polygons(
            [split_box, np.array([[2.0, 0.0], [3.0, 0.0], [2.0, 1.0]])]),
        "touching_boxes": Obstacles.from_polygons(
            [box((0, 0), (1, 1)), box((1, 0), (2, 1)), box((0.5, 1), (1.5, 2))]),
        "stars": Obstacles.from_polygons([star(rng, c) for c in rng.uniform(-1, 1, (4, 2))]),
        "scale64": load_scenario("scale", num_robots=64).obstacles,
        "paper": load_scenario("paper").obstacles,
    }


OBSTACLES = obstacle_sets()
PACKED = {k: K.prepare_obstacles(v) for k, v in OBSTACLES.items()}


def special_points(obs: Obstacles) -> np.ndarray:
    """Vertices, edge midpoints and points 1e-13 / 1e-9 off them, bbox corners, centroids."""
    if obs.num_polygons == 0:
        return np.array([[0.0, 0.0], [1.0, 1.0], [0.5, 0.5]])
    v = obs.vertices
    mid = 0.5 * (obs.edge_start + obs.edge_end)
    base = np.concatenate([v, mid, *obs.bounds(),
                           np.array([obs.polygon(k).mean(0) for k in range(obs.num_polygons)])])
    offs = [np.zeros(2), *(s * np.array(d) for s in (1e-13, 1e-9)
                           for d in ((1, 0), (0, 1), (-1, 0), (0, -1)))]
    return np.concatenate([base + o for o in offs])


def random_points(obs: Obstacles, rng, n: int) -> np.ndarray:
    if obs.num_polygons == 0:
        return rng.uniform(-1, 2, (n, 2))
    lo, hi = obs.vertices.min(0), obs.vertices.max(0)
    pad = 0.2 * (hi - lo)
    return rng.uniform(lo - pad, hi + pad, (n, 2))


def segment_cases(name: str, seed: int):
    """(p, q): random segments, short random ones, and all pairs of a subset of special
    points (collinear overlaps, edges, diagonals inside, vertex touches), plus zero-length."""
    obs = OBSTACLES[name]
    rng = np.random.default_rng(seed)
    p = random_points(obs, rng, 300)
    q = np.concatenate([random_points(obs, rng, 150), p[150:] + rng.normal(0, 0.05, (150, 2))])
    sp = special_points(obs)
    sp = sp[rng.choice(len(sp), size=min(len(sp), 40), replace=False)]
    i, j = np.triu_indices(len(sp))  # includes i == j: zero-length segments
    return np.concatenate([p, sp[i], p[:20]]), np.concatenate([q, sp[j], p[:20]])


# ---------------------------------------------------------------------- geometry
@pytest.mark.parametrize("name", list(OBSTACLES))
@pytest.mark.parametrize("seed", range(3))
def test_segments_occluded_matches_oracle(name, seed):
    obs, packed = OBSTACLES[name], PACKED[name]
    p, q = segment_cases(name, seed)
    want = O.segments_occluded(obs, p, q)
    got = K.segments_occluded(p, q, packed)
    assert got.dtype == np.bool_
    np.testing.assert_array_equal(got, want)
    if obs.num_polygons and name != "scale64":
        assert want.any() and (~want).any()


@pytest.mark.parametrize("name", list(OBSTACLES))
@pytest.mark.parametrize("cap", [np.inf, 0.3, 0.05, 0.0])
@pytest.mark.parametrize("clear", [False, True])
def test_segment_clearance_matches_oracle(name, cap, clear):
    obs, packed = OBSTACLES[name], PACKED[name]
    p, q = segment_cases(name, 11)
    want = O.segment_clearance(obs, p, q, cap=cap, clear=clear)
    got = K.segment_clearance(p, q, packed, cap, clear)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("name", list(OBSTACLES))
@pytest.mark.parametrize("cap", [np.inf, 0.5, 0.04, 0.0])
def test_point_distance_and_contains_match_oracle(name, cap):
    obs, packed = OBSTACLES[name], PACKED[name]
    rng = np.random.default_rng(3)
    x = np.concatenate([random_points(obs, rng, 400), special_points(obs)])
    np.testing.assert_array_equal(K.contains(x, packed), O.contains(obs, x))
    np.testing.assert_array_equal(K.point_distance(x, packed, cap), O.distance(obs, x, cap=cap))


def test_boundary_points_are_contained_at_distance_zero():
    obs, packed = OBSTACLES["split_box_triangle"], PACKED["split_box_triangle"]
    on = np.concatenate([obs.vertices, 0.5 * (obs.edge_start + obs.edge_end)])
    assert K.contains(on, packed).all()
    np.testing.assert_array_equal(K.point_distance(on, packed, np.inf), 0.0)
    # segments lying along an edge, through a vertex, and wholly inside
    p = np.array([[0.2, 0.0], [-1.0, 0.0], [0.0, 2.0], [0.2, 0.2], [0.5, 0.5], [1.5, 0.0]])
    q = np.array([[0.8, 0.0], [4.0, 0.0], [2.0, 0.0], [0.8, 0.8], [0.5, 0.5], [1.9, 0.0]])
    np.testing.assert_array_equal(K.segments_occluded(p, q, packed),
                                  [True, True, True, True, True, False])


def test_empty_inputs_and_empty_obstacles():
    packed = PACKED["empty"]
    z = np.zeros((0, 2))
    assert K.segments_occluded(z, z, PACKED["unit_box"]).shape == (0,)
    assert K.segment_clearance(z, z, PACKED["unit_box"], 1.0, False).shape == (0,)
    x = np.array([[0.5, 0.5], [3.0, 3.0]])
    assert not K.segments_occluded(x, x[::-1].copy(), packed).any()
    np.testing.assert_array_equal(K.segment_clearance(x, x, packed, 0.7, False), 0.7)
    np.testing.assert_array_equal(K.point_distance(x, packed, 0.7), np.inf)  # as the oracle
    assert not K.contains(x, packed).any()


@settings(max_examples=150, deadline=None)
@given(st.lists(st.sampled_from([0.0, 0.5, 1.0, 1.5, 1e-13, 1 - 1e-13, 2.0, -0.5]),
                min_size=4, max_size=4),
       st.sampled_from(["unit_box", "touching_boxes", "split_box_triangle"]))
def test_lattice_segments_match_oracle(coords, name):
    """Segments between lattice points: exact touches, collinear overlaps and shared edges."""
    obs, packed = OBSTACLES[name], PACKED[name]
    p, q = np.array([coords[:2]]), np.array([coords[2:]])
    assert K.segments_occluded(p, q, packed)[0] == O.segments_occluded(obs, p, q)[0]
    want = O.segment_clearance(obs, p, q, 0.25)[0]
    assert K.segment_clearance(p, q, packed, 0.25, False)[0] == want
    assert K.contains(p, packed)[0] == O.contains(obs, p)[0]


# ---------------------------------------------------------------------- neighbour searches
def robot_sets():
    rng = np.random.default_rng(5)
    lattice = np.stack(np.meshgrid(np.arange(6) * 0.5, np.arange(5) * 0.5), -1).reshape(-1, 2)
    return {
        "n0": np.zeros((0, 2)), "n1": np.zeros((1, 2)), "n2": np.array([[0.0, 0.0], [0.5, 0.0]]),
        "coincident": np.repeat([[1.0, 2.0]], 5, axis=0),
        "lattice_exact_r": lattice,  # neighbours exactly r = 0.5 apart
        "line": np.stack([np.linspace(0, 100, 300), np.zeros(300)], axis=1),
        "sparse": rng.uniform(-1e4, 1e4, (50, 2)),
        "dense100": rng.uniform(0, 3, (100, 2)),
        "scale1024": load_scenario("scale", num_robots=1024).sample_positions(
            np.random.default_rng(0)),
    }


ROBOTS = robot_sets()


@pytest.mark.parametrize("name", list(ROBOTS))
@pytest.mark.parametrize("r", [0.0, 0.1, 0.5, 2.0, np.inf])
def test_pairs_within_matches_range_edges(name, r):
    x = ROBOTS[name]
    if r == np.inf and len(x) > 400:
        x = x[:400]
    got = K.pairs_within(x, r)
    assert got.dtype == np.int64 and got.shape[1] == 2
    np.testing.assert_array_equal(got, range_edges(x, r))


@pytest.mark.parametrize("r", [0.0, 0.07, 0.3, np.inf])
@pytest.mark.parametrize("cell", [0.02, 0.1, 1.0])
def test_points_near_matches_sparse_distance_matrix(r, cell):
    samples = OBSTACLES["scale64"].sample_boundary(0.02)
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(0, 2.4, (200, 2)), samples[:5]])  # robots on samples too
    i, o, d = K.points_near(x, K.sample_grid(samples, cell), r)
    m = cKDTree(x).sparse_distance_matrix(cKDTree(samples), r, output_type="ndarray")
    got = sorted(zip(i.tolist(), o.tolist(), d.tolist(), strict=True))
    want = sorted(zip(m["i"].tolist(), m["j"].tolist(), m["v"].tolist(), strict=True))
    assert got == want
    empty = K.sample_grid(np.zeros((0, 2)))
    assert len(K.points_near(x, empty, r)[0]) == 0


# ---------------------------------------------------------------------- filter stages
def filter_case(scenario: str, n: int, method="mlccst", **overrides):
    """The scenario and the numpy oracle of its filter's stages (``tests/oracles.py``)."""
    sc = load_scenario(scenario, num_robots=n)
    filt = MLCCSTFilter.from_scenario(sc, method=method, **overrides)
    return sc, LegacyFilter(filt)


def states(sc, count=4, seed=0):
    """The seeded start, then jittered copies (some colliding, some crossing obstacles)."""
    x0 = sc.sample_positions(np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    out = [x0]
    for k in range(1, count):
        out.append(x0 + rng.normal(0, 0.06 * k, x0.shape))
    x = x0.copy()
    x[1] = x[0]  # coincident robots
    out.append(x)
    return out


def packed_for(filt):
    return K.prepare_obstacles(filt.obstacles), K.sample_grid(filt.samples, 0.1)


CASES = [("scale", 16), ("scale", 64), ("scale", 256), ("paper", 40), ("paper", 8)]


@pytest.mark.parametrize(("scenario", "n"), CASES)
@pytest.mark.parametrize("method", ["mlccst", "mccst"])
def test_candidate_graph_matches_filter(scenario, n, method):
    sc, filt = filter_case(scenario, n, method)
    obs, sgrid = packed_for(filt)
    p = filt.params
    cap = p.delta / p.clearance_fraction
    for x in states(sc):
        want = filt._candidates(x)
        edges, delta, pen, clr = K.candidate_graph(x, p.r_comm, obs, sgrid, filt.uses_los, cap,
                                                   p.clearance_fraction, filt.delta_floor,
                                                   p.delta)
        np.testing.assert_array_equal(edges, want.edges)
        np.testing.assert_array_equal(delta, want.delta)
        np.testing.assert_array_equal(pen, want.penalised)
        if filt.uses_los:
            np.testing.assert_array_equal(
                clr, O.segment_clearance(filt.obstacles, x[edges[:, 0]], x[edges[:, 1]], cap, True))
            np.testing.assert_array_equal(K.candidate_edges(x, p.r_comm, obs, True),
                                          los_edges(x, filt.obstacles, p.r_comm))
        # thickness of arbitrary (e.g. fixed-tree) edges, occluded ones included
        tree = range_edges(x, p.r_comm)[::3].copy()
        clr_t, delta_t, pen_t = K.edge_thickness(x, tree, obs, sgrid, cap, p.clearance_fraction,
                                                 filt.delta_floor, p.delta, filt.uses_los)
        want_d, want_p = filt._thickness(x, tree)
        np.testing.assert_array_equal(delta_t, want_d)
        np.testing.assert_array_equal(pen_t, want_p)


def test_candidate_graph_penalises_some_edges():
    """The sample test is exercised: crowded scale states have clamped, penalised edges."""
    sc, filt = filter_case("scale", 256)
    obs, sgrid = packed_for(filt)
    p = filt.params
    total = 0
    for x in states(sc, 5):
        total += K.candidate_graph(x, p.r_comm, obs, sgrid, True, p.delta / p.clearance_fraction,
                                   p.clearance_fraction, filt.delta_floor, p.delta)[2].sum()
    assert total > 0


def oracle_rows(x, filt, tree, delta, margin, derivative, prune, wall, keep_implied=False):
    """{key: (ci, cj, b)} of the package's row builders + pruning (the implied rows are
    dropped unless ``keep_implied``), each sample row labelled with its sample by building
    the sample rows one sample at a time."""
    p = filt.params
    out = {}

    def add(rows, sample):
        rows, _ = B.build_rows(x, [rows], filt.speed, prune and not keep_implied)
        for r in range(len(rows)):
            side = int(np.argmax(np.abs(rows.ci[r]))) + 2 * int(rows.ci[r].sum() > 0) \
                if rows.kind[r] == B.WALL else -1
            key = (int(rows.kind[r]), int(rows.i[r]), int(rows.j[r]), int(rows.edge[r]),
                   sample, side)
            assert key not in out
            out[key] = (rows.ci[r], rows.cj[r], rows.b[r])

    add(O.safety_rows(x, p.r_safe, p.gamma, p.u_max, prune), -1)
    if wall:
        add(O.wall_rows(x, filt.workspace[0] + p.r_wall, filt.workspace[1] - p.r_wall,
                        p.gamma), -1)
    add(O.range_rows(x, tree, p.r_comm, p.gamma, p.range_margin), -1)
    for o in range(len(filt.samples)):
        s = filt.samples[o : o + 1]
        add(O.obstacle_rows(x, s, p.r_obs_samples, p.gamma, p.u_max, prune), o)
        add(O.los_rows(x, tree, delta, s, p.gamma, p.u_max, margin, derivative, prune), o)
    return out


def kernel_rows(out):
    i, ci, j, cj, b, kind, edge, sample = out
    assert ci.flags.c_contiguous and kind.dtype == np.int8
    rows = {}
    for r in range(len(b)):
        side = int(np.argmax(np.abs(ci[r]))) + 2 * int(ci[r].sum() > 0) \
            if kind[r] == B.WALL else -1
        key = (int(kind[r]), int(i[r]), int(j[r]), int(edge[r]), int(sample[r]), side)
        assert key not in rows
        rows[key] = (ci[r], cj[r], b[r])
    return rows


ROW_CASES = [("scale", 16, "polygon"), ("scale", 64, "box"), ("paper", 12, "polygon")]


@pytest.mark.parametrize(("scenario", "n", "speed"), ROW_CASES)
@pytest.mark.parametrize("derivative", ["paper", "exact"])
@pytest.mark.parametrize(("prune", "keep_implied"), [(True, False), (True, True), (False, False)])
def test_barrier_rows_match_row_builders(scenario, n, speed, derivative, prune, keep_implied):
    """Same rows as the builders; ``keep_implied`` checks the search radii on their own."""
    sc, filt = filter_case(scenario, n, speed_limit=speed, los_derivative=derivative)
    obs, sgrid = packed_for(filt)
    p = filt.params
    rp = K.row_params(p.r_safe, p.r_obs_samples, p.r_comm, p.gamma, p.u_max, p.range_margin,
                      p.r_wall, filt.workspace)
    box_w, verts = K.speed_args(filt.speed)
    for k, x in enumerate(states(sc, 3)):
        graph = filt._candidates(x)
        tree = graph.edges[: n - 1].copy()
        delta = graph.delta[: n - 1].copy()
        margin = np.minimum(p.los_margin * (p.dt * p.pair_speed / delta) ** 2,
                            0.5 * p.gamma * (1.0 / p.clearance_fraction**2 - 1.0))
        wall = k != 1
        want = oracle_rows(x, filt, tree, delta, margin, derivative, prune, wall, keep_implied)
        got = kernel_rows(K.barrier_rows(x, tree, delta, margin, sgrid, rp, box_w, verts, wall,
                                         True, derivative == "exact", prune, keep_implied))
        assert got.keys() == want.keys()
        for key, (ci, cj, b) in want.items():
            np.testing.assert_allclose(got[key][0], ci, **TOL)
            np.testing.assert_allclose(got[key][1], cj, **TOL)
            np.testing.assert_allclose(got[key][2], b, **TOL)
        f = len(filt.samples)
        unpruned = n * (n - 1) // 2 + n * f + 4 * n * wall + len(tree) * (1 + f)
        assert (len(got) < unpruned) if prune else (len(got) == unpruned)


@pytest.mark.parametrize("n", [1, 2])
def test_barrier_rows_tiny_teams_and_no_samples(n):
    sc, filt = filter_case("paper", 8)
    x = sc.sample_positions(np.random.default_rng(0))[:n].copy()
    p = filt.params
    rp = K.row_params(p.r_safe, p.r_obs_samples, p.r_comm, p.gamma, p.u_max, p.range_margin,
                      p.r_wall, filt.workspace)
    box_w, verts = K.speed_args(filt.speed)
    tree = np.array([[0, 1]]) if n == 2 else np.zeros((0, 2), dtype=np.int64)
    d = np.full(len(tree), p.delta)
    for sgrid in (K.sample_grid(filt.samples), K.sample_grid(np.zeros((0, 2)))):
        out = K.barrier_rows(x, tree, d, d, sgrid, rp, box_w, verts, True, True, False, False)
        kinds = np.bincount(out[5], minlength=5)
        f = len(sgrid[0])
        assert kinds.tolist() == [n * (n - 1) // 2, n * f, 4 * n, len(tree), len(tree) * f]


# ---------------------------------------------------------------------- exact next-state check
VERIFY_CASES = [("scale", 16, "mlccst"), ("scale", 64, "mccst"), ("paper", 40, "mlccst"),
                ("paper", 8, "mlccst")]


@pytest.mark.parametrize(("scenario", "n", "method"), VERIFY_CASES)
@pytest.mark.parametrize("workspace", [True, False])
def test_violations_and_verify_match_filter(scenario, n, method, workspace):
    sc = load_scenario(scenario, num_robots=n)
    filt = LegacyFilter(MLCCSTFilter(sc.obstacles, sc.groups, limits=sc.limits, method=method,
                        workspace=sc.workspace if workspace else None))
    obs = K.prepare_obstacles(filt.obstacles)
    p = filt.params
    vp = K.verify_params(p.r_safe, p.r_obs, p.r_wall, p.r_comm, GEOM_TOL, filt.workspace)
    rng = np.random.default_rng(n)
    for x in states(sc):
        tree = filt._candidates(x).edges[: n - 1].copy()
        want = filt._violations(x, tree)
        np.testing.assert_array_equal(
            K.violations(x, tree, obs, vp, workspace, filt.uses_los), want)
        for scale in (0.05, 0.2, 1.0, 5.0):
            u = rng.normal(0, scale, x.shape)
            step, k, failed = K.verify_step(x, u, tree, obs, vp, workspace, filt.uses_los, p.dt,
                                            p.max_backtracks)
            w_step, w_k, w_failed = filt._verify(x, u, tree)
            assert k == w_k
            np.testing.assert_array_equal(step, w_step)
            np.testing.assert_array_equal(tree[failed], w_failed)


@pytest.mark.parametrize("offset", [-3e-9, -1e-9, -5e-10, 0.0, 5e-10, 1e-9, 3e-9])
def test_violations_at_the_tolerance_boundaries(offset):
    """Robots placed at each threshold (r_safe - tol, r_obs - tol, wall +- tol, r_comm + tol)
    give the filter's flags."""
    ws = np.array([[-2.0, -2.0], [3.0, 3.0]])
    filt = LegacyFilter(MLCCSTFilter(OBSTACLES["unit_box"], np.zeros(8, dtype=int), workspace=ws))
    p = filt.params
    vp = K.verify_params(p.r_safe, p.r_obs, p.r_wall, p.r_comm, GEOM_TOL, ws)
    obs = K.prepare_obstacles(filt.obstacles)
    x = np.array([
        [-1.0, -1.0], [-1.0 + p.r_safe - GEOM_TOL + offset, -1.0],     # collision threshold
        [1.0 + p.r_obs - GEOM_TOL + offset, 0.5],                      # obstacle threshold
        [-2.0 + p.r_wall - GEOM_TOL + offset, 1.5],                    # lower wall
        [2.5, 3.0 - p.r_wall + GEOM_TOL + offset],                     # upper wall
        [2.5, 2.0], [2.5 - p.r_comm - GEOM_TOL - offset, 2.0],         # range threshold
        [1.5 + offset, 1.0 + offset],                                  # touches the corner
    ])
    tree = np.array([[5, 6], [7, 0], [0, 1]])
    for xs in (x, x[[0, 1, 5]], x[[2, 5]], x[[3, 5]], x[[4, 5]]):
        t = tree if len(xs) == len(x) else tree[:0]
        np.testing.assert_array_equal(K.violations(xs, t, obs, vp, True, True),
                                      filt._violations(xs, t))


@pytest.mark.parametrize("n", [1, 2, 9])
def test_filter_stages_without_obstacles(n):
    ws = np.array([[0.0, 0.0], [1.0, 1.0]])
    filt = LegacyFilter(MLCCSTFilter(Obstacles.empty(), np.zeros(n, dtype=int), workspace=ws))
    p = filt.params
    obs, sgrid = packed_for(filt)
    vp = K.verify_params(p.r_safe, p.r_obs, p.r_wall, p.r_comm, GEOM_TOL, ws)
    rng = np.random.default_rng(n)
    x = rng.uniform(0.1, 0.9, (n, 2))
    x[-1] = x[0]  # coincident robots (n = 1: the same robot)
    want = filt._candidates(x)
    edges, delta, pen, _ = K.candidate_graph(x, p.r_comm, obs, sgrid, True, 0.05, 0.9,
                                             filt.delta_floor, p.delta)
    np.testing.assert_array_equal(edges, want.edges)
    np.testing.assert_array_equal(delta, want.delta)
    np.testing.assert_array_equal(pen, want.penalised)
    tree = edges[: n - 1].copy()
    np.testing.assert_array_equal(K.violations(x, tree, obs, vp, True, True),
                                  filt._violations(x, tree))
    u = rng.normal(0, 1.0, x.shape)
    step, k, failed = K.verify_step(x, u, tree, obs, vp, True, True, p.dt, p.max_backtracks)
    w_step, w_k, w_failed = filt._verify(x, u, tree)
    assert k == w_k
    np.testing.assert_array_equal(step, w_step)
    np.testing.assert_array_equal(tree[failed], w_failed)


def test_violations_flag_every_kind():
    obs = K.prepare_obstacles(OBSTACLES["unit_box"])
    vp = K.verify_params(0.04, 0.04, 0.0, 0.5, GEOM_TOL, np.array([[-2.0, -2.0], [3.0, 3.0]]))
    x = np.array([[1.5, 1.5], [1.5, 1.52], [0.5, 1.02], [3.5, 0.0], [-0.5, 0.5]])
    tree = np.array([[0, 1], [0, 3], [2, 4], [4, 0]])
    flags = K.violations(x, tree, obs, vp, True, True)
    # collision (0-1), obstacle (robot 2), wall (robot 3); 0-3 too long, 2-4 and 4-0 occluded
    assert flags.tolist() == [True, True, True, False, True, True, True]
    assert K.violations(x[:1], tree[:0], obs, vp, False, True).tolist() == [False, False, False]
    assert K.violations(np.zeros((0, 2)), tree[:0], obs, vp, True, True).tolist() == [False] * 3


# ---------------------------------------------------------------------- cache hygiene
def test_stale_cache_files_are_removed_when_sources_change(tmp_path):
    class Fake:
        class _cache:
            _cache_path = str(tmp_path / "cache")

    assert not _cache.invalidate_stale(Fake)  # fresh directory: stamped, nothing to remove
    (tmp_path / "cache" / "geometry.f-1.py311.nbi").write_text("x")
    assert not _cache.invalidate_stale(Fake)  # stamp matches: cached code is current
    (tmp_path / "cache" / _cache._STAMP).write_text("old sources")
    assert _cache.invalidate_stale(Fake)
    assert not (tmp_path / "cache" / "geometry.f-1.py311.nbi").exists()
    assert (tmp_path / "cache" / _cache._STAMP).read_text() == _cache.sources_digest()
