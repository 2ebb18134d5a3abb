"""The env's compiled per-step figures (mlccst_env.kernels.team) against their numpy oracles
(``tests/oracles.py``): LOS graph, connectivity flags, lambda_2, distances, observations
(k nearest by cKDTree) and roadmap waypoints, on the built-in scenarios at several sizes,
jittered (colliding, disconnected, inside-obstacle) states and tiny teams."""

from __future__ import annotations

import numpy as np
import oracles as O
import pytest

from mlccst_env import kernels as K
from mlccst_env.envs.observation import ObservationLayout, build_observations
from mlccst_env.errors import InputError
from mlccst_env.geometry import Obstacles
from mlccst_env.scenarios import Scenario, load_scenario
from mlccst_env.world import World

CASES = [("paper", 40), ("paper", 8), ("scale", 64), ("scale", 200), ("narrow_doors", None),
         ("concave", None)]


def worlds(name, n, dynamics="single_integrator", count=4):
    """The seeded start, then copies jittered harder and harder (collisions, robots inside
    obstacles, broken LOS), all valid World states (no check)."""
    sc = load_scenario(name, num_robots=n)
    rng = np.random.default_rng(0)
    w0 = World.from_scenario(sc, rng, dynamics)
    out = [w0]
    for k in range(1, count):
        x = w0.positions + rng.normal(0, 0.1 * k, w0.positions.shape)
        w = World(sc, x, w0.headings, dynamics, check=False)
        w.targets = w0.targets.copy()
        out.append(w)
    return out


def assert_figures_equal(got, want):
    edges, connected, lam, flags, sub_lam, min_robot, min_obs = got
    np.testing.assert_array_equal(edges, want[0])
    assert connected == want[1]
    assert lam == pytest.approx(want[2], rel=1e-12, abs=1e-12)
    np.testing.assert_array_equal(flags, want[3])
    np.testing.assert_allclose(sub_lam, want[4], rtol=1e-12, atol=1e-12)
    assert min_robot == pytest.approx(want[5], rel=1e-15)
    assert min_obs == want[6]


@pytest.mark.parametrize(("name", "n"), CASES)
@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_team_figures_match_oracle(name, n, dynamics):
    seen = set()
    for w in worlds(name, n, dynamics):
        want = O.team_figures(w)
        assert_figures_equal(w._figures(), want)
        c = w.connectivity()
        assert c.connected == want[1] and c.num_edges == len(want[0])
        assert c.subgroup_connected == tuple(bool(f) for f in want[3])
        seen.add((bool(want[1]), bool(np.all(want[3]))))
    assert (True, True) in seen and len(seen) > 1  # connected and broken states both met


def test_team_figures_tiny_teams_and_no_obstacles():
    packed = K.prepare_obstacles(Obstacles.empty())
    for x, groups, m in [(np.zeros((0, 2)), np.zeros(0, dtype=np.int64), 1),
                         (np.array([[0.0, 0.0]]), np.zeros(1, dtype=np.int64), 1),
                         (np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([0, 1]), 2),
                         (np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.0]]), np.array([0, 0, 0]), 1)]:
        edges, connected, lam, flags, sub_lam, min_robot, min_obs = K.team_figures(
            x, groups, m, packed, 0.5, True)
        n = len(x)
        assert min_obs == np.inf
        assert connected == (n <= 1 or len(edges) >= n - 1)
        if n == 2:  # out of range: two singleton subgroups, connected each, not together
            assert not connected and lam == 0.0 and flags.tolist() == [True, True]
            assert min_robot == 3.0
        if n == 3:  # coincident robots: distance 0, a triangle, lambda_2 = 3
            assert min_robot == 0.0 and lam == pytest.approx(3.0)
        if n < 2:
            assert min_robot == np.inf and lam == 0.0
    lam = K.team_figures(np.array([[0.0, 0.0], [0.3, 0.0]]), np.zeros(2, dtype=np.int64), 1,
                         packed, 0.5, False)[2]
    assert lam == 0.0  # skipped on request


@pytest.mark.parametrize(("name", "n"), CASES)
@pytest.mark.parametrize(("k", "ko"), [(6, 4), (3, 0), (60, 9)])
def test_observations_match_oracle(name, n, k, ko):
    for w in worlds(name, n):
        layout = ObservationLayout(w.scenario.num_subgroups, k, ko)
        got = build_observations(w, layout)
        assert got.dtype == np.float32 and got.shape == (w.num_robots, layout.dim)
        np.testing.assert_array_equal(got, O.build_observations(w, layout))


def test_observations_without_obstacles_or_neighbours():
    sc = load_scenario("paper", num_robots=8)
    bare = Scenario("bare", sc.workspace, Obstacles.empty(), sc.subgroups, sc.limits)
    w = World.from_scenario(bare, np.random.default_rng(1))
    layout = ObservationLayout(bare.num_subgroups, 6, 4)
    got = build_observations(w, layout)
    np.testing.assert_array_equal(got, O.build_observations(w, layout))
    assert not got[:, layout.slice("obstacle_points")].any()  # all padding
    one = K.observations(np.zeros((1, 2)), np.zeros(1, dtype=np.int64), 1, np.ones((1, 2)),
                         np.ones((1, 2)), np.zeros((0, 2), dtype=np.int64),
                         K.sample_grid(np.zeros((0, 2))), 6, 4)
    assert one.shape == (1, 6 + 1 + 30 + 12) and one[0, 7:].sum() == 0  # no neighbours


@pytest.mark.parametrize(("name", "n"), CASES)
def test_waypoints_match_oracle(name, n):
    some_detour = False
    for w in worlds(name, n, count=6):
        got = w.waypoints()
        want = O.roadmap_waypoints(w.roadmap, w.positions, w.targets)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(w.roadmap.waypoints(w.positions, w.targets), want)
        some_detour |= bool(np.any(got != w.targets))
    if w.obstacles.num_polygons:
        assert some_detour  # the roadmap was used, not only straight pulls


@pytest.mark.parametrize("name", ["paper", "random:3", "random:8", "concave", "narrow_doors"])
@pytest.mark.parametrize("clearance", [0.05, 0.0])
def test_cost_to_go_kernel_is_the_numpy_table(name, clearance):
    """Every node's path length to targets in the open, near and inside the obstacles, by
    clearance and by plain occlusion (clearance 0)."""
    from mlccst_env.world.navigation import Roadmap

    sc = load_scenario(name, num_robots=8)
    rm = Roadmap(sc.obstacles, sc.workspace, clearance=clearance)
    rng = np.random.default_rng(1)
    lo, hi = np.asarray(sc.workspace, dtype=float)
    targets = np.concatenate([rng.uniform(lo, hi, (24, 2)), sc.obstacles.vertices[:6],
                              sc.obstacles.vertices[:3] + 0.02])
    got = rm.cost_to_go(targets)
    want = O.roadmap_cost_to_go(rm, targets)
    np.testing.assert_array_equal(got, want)
    assert np.isfinite(got).any() and (len(rm.nodes) == 0 or (~np.isfinite(got)).any())


@pytest.mark.parametrize("seed", range(6))
def test_unique_rows_is_numpys_unique(seed):
    from mlccst_env.world.navigation import unique_rows

    rng = np.random.default_rng(seed)
    a = rng.integers(0, 3, (int(rng.integers(1, 30)), 2)).astype(float) * 0.5
    a[:2] = rng.normal(size=(2, 2))
    uniq, inv = unique_rows(a)
    want_u, want_i = np.unique(a, axis=0, return_inverse=True)
    np.testing.assert_array_equal(uniq, want_u)
    np.testing.assert_array_equal(inv, want_i.ravel())
    assert inv.dtype == np.int64 and len(unique_rows(a[:0])[1]) == 0


@pytest.mark.parametrize("name", ["paper", "random:3", "concave"])
def test_waypoints_near_the_obstacles_match_oracle(name):
    """Robots on the obstacles' edges, within the roadmap's clearance of them and inside
    them: where the compiled clearance test decides at the first near edge (and the
    fallback to unoccluded nodes runs), the waypoints are still the oracle's."""
    sc = load_scenario(name, num_robots=8)
    w0 = World.from_scenario(sc, np.random.default_rng(2))
    es, ee = sc.obstacles.edge_start, sc.obstacles.edge_end
    c = w0.roadmap.clearance
    rng = np.random.default_rng(5)
    detours = 0
    for _ in range(40):
        e = rng.integers(len(es), size=8)
        t = rng.uniform(0, 1, (8, 1))
        edge = es[e] + t * (ee[e] - es[e])
        x = edge + rng.normal(0, c, (8, 2)) * rng.choice([0.0, 0.5, 1.0, 2.0], (8, 1))
        w = World(sc, x, None, check=False)
        w.targets = w0.targets.copy()
        want = O.roadmap_waypoints(w.roadmap, w.positions, w.targets)
        np.testing.assert_array_equal(w.waypoints(), want)
        detours += int(np.any(want != w.targets, axis=1).sum())
    assert detours > 40  # most robots near an obstacle took a roadmap node


@pytest.mark.parametrize("name", ["paper", "random:1", "concave"])
def test_waypoint_hints_change_no_waypoint(name):
    """World.observe keeps, per robot and roadmap node, the edge that blocked the way there
    and tries it first next step (kernels.waypoints_hinted): over a walk of small steps, and
    from hints of random edges, the waypoints are the oracle's at every step."""
    sc = load_scenario(name, num_robots=8)
    rng = np.random.default_rng(6)
    w = World.from_scenario(sc, rng)
    layout = ObservationLayout(sc.num_subgroups)
    w.observe(layout.neighbours, layout.obstacle_points)
    assert w._hints is not None and (w._hints >= 0).any()  # some ways were blocked
    for step in range(60):
        if step == 30:  # any hint is only a first guess
            w._hints[:] = rng.integers(-1, len(sc.obstacles.edge_start), w._hints.shape)
        x = w.positions + rng.normal(0, 0.01, w.positions.shape)
        w.positions = x
        w._cache = {}
        w.observe(layout.neighbours, layout.obstacle_points)
        np.testing.assert_array_equal(w._cache["wp"],
                                      O.roadmap_waypoints(w.roadmap, w.positions, w.targets))


def test_waypoint_table_follows_the_targets():
    w = worlds("paper", 8, count=1)[0]
    first = w.waypoints().copy()
    w.targets = w.targets[::-1].copy()
    w._cache.clear()
    np.testing.assert_array_equal(w.waypoints(),
                                  O.roadmap_waypoints(w.roadmap, w.positions, w.targets))
    assert first.shape == w.targets.shape


def test_clip_saturate_matches_to_velocity_oracle():
    from mlccst_env.envs.actions import to_velocity
    from mlccst_env.world.limits import saturate

    rng = np.random.default_rng(3)
    a = np.concatenate([rng.normal(0, 1.5, (300, 2)), [[0.0, 0.0], [1.0, 1.0], [-5.0, 0.2]]])
    u_max = 0.2
    want_unit = saturate(np.clip(a, -1.0, 1.0) * u_max, u_max)
    want_vel = saturate(np.clip(a, -u_max, u_max), u_max)
    np.testing.assert_array_equal(K.clip_saturate(a, 1.0, u_max, u_max), want_unit)
    np.testing.assert_array_equal(K.clip_saturate(a, u_max, 1.0, u_max), want_vel)
    np.testing.assert_array_equal(to_velocity(a, u_max, "unit"), want_unit)
    np.testing.assert_array_equal(to_velocity(a.reshape(3, -1, 2), u_max, "velocity"),
                                  want_vel.reshape(3, -1, 2))
    assert np.linalg.norm(want_unit, axis=1).max() <= u_max * (1 + 1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_greedy_accept_matches_the_sampler_loop(seed):
    rng = np.random.default_rng(seed)
    cand = rng.uniform(0, 1, (80, 2))
    cand[5] = cand[3]  # a duplicate is refused
    for pool, need, d in [(np.zeros((0, 2)), 30, 0.08), (rng.uniform(0, 1, (20, 2)), 50, 0.1),
                          (rng.uniform(0, 1, (5, 2)), 3, 0.05)]:
        got = K.greedy_accept(cand, pool, need, d)
        np.testing.assert_array_equal(got, O.greedy_accept(cand, pool, need, d))
        assert len(got) <= need
    assert len(K.greedy_accept(cand, cand[:0].copy(), 0, 0.1)) == 0  # nothing needed


def test_sampled_starts_are_valid_and_reproducible():
    for name, n in [("paper", 40), ("scale", 64), ("narrow_doors", None)]:
        sc = load_scenario(name, num_robots=n)
        a = sc.sample_positions(np.random.default_rng(3))
        b = sc.sample_positions(np.random.default_rng(3))
        np.testing.assert_array_equal(a, b)
        assert sc.check_positions(a, strict=False, robots=None) is None
        w = World(sc, a)
        c = w.connectivity()
        assert c.connected and all(c.subgroup_connected)


@pytest.mark.parametrize(("name", "n"), [("paper", 8), ("scale", 64), ("concave", None)])
def test_team_step_fills_the_same_figures(name, n):
    """World.observe (one team_step call) caches exactly what the separate kernels give."""
    for w in worlds(name, n, "unicycle"):
        layout = ObservationLayout(w.scenario.num_subgroups)
        got = w.observe(layout.neighbours, layout.obstacle_points)
        np.testing.assert_array_equal(got, O.build_observations(w, layout))
        assert_figures_equal(w._cache["fig"], O.team_figures(w))
        np.testing.assert_array_equal(w._cache["wp"],
                                      O.roadmap_waypoints(w.roadmap, w.positions, w.targets))
        np.testing.assert_array_equal(w.target_distances(),
                                      np.linalg.norm(w.positions - w.targets, axis=1))


@pytest.mark.parametrize(("name", "n"), [("paper", 8), ("scale", 40)])
def test_observe_keeps_lambda2_while_the_edges_stay(name, n):
    """World.observe reuses the lambda_2 figures of its last graph while the edges stay, a
    subgroup's while the edges inside it stay (kernels.kept_lambdas), and recomputes them
    when they change: bit for bit the figures of a fresh team_figures call, on a seeded
    random walk."""
    w = worlds(name, n)[0]
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(60):
        before = w._lambdas[0][0, :max(w._lambdas[1][0], 0)].copy() if w._lambdas else None
        w.step(rng.uniform(-1, 1, (n, 2)) * w.limits.u_max)
        w.observe(6, 4)
        got = w._cache["fig"]
        want = K.team_figures(w.bodies, w.groups, w.scenario.num_subgroups,
                              w.obstacles.kernel_arrays(), w.limits.r_comm, True)
        assert got[2] == want[2] and np.array_equal(got[4], want[4])
        hits += before is not None and np.array_equal(before, got[0])
    assert 0 < hits < 60  # both paths taken
    edges, count, vals = w._lambdas
    assert count[0] == len(w._cache["fig"][0])
    vals[0, 0] = -7.0  # the same edges: the kept value is what a step returns
    w._cache.clear()
    w.observe(6, 4)
    assert w._cache["fig"][2] == -7.0
    edges[0, 0] += 1  # another graph: recomputed
    w._cache.clear()
    w.observe(6, 4)
    assert w._cache["fig"][2] == want[2] and count[0] == len(want[0])
    # one more edge, across subgroups: the team's figure is recomputed, every subgroup's kept
    i, j = 0, int(np.flatnonzero(w.groups != w.groups[0])[0])
    edges[0, count[0]] = (i, j)
    count[0] += 1
    vals[0, 1:] = -5.0
    w._cache.clear()
    w.observe(6, 4)
    assert w._cache["fig"][2] == want[2] and (w._cache["fig"][4] == -5.0).all()


@pytest.mark.parametrize("name", ["paper", "scale"])
def test_task_distances_kernel_is_the_numpy_oracle(name):
    """World.task_distances (compiled) against metrics.task_distances (numpy), bit for bit,
    on random points of every built-in family with sites and circles."""
    from mlccst_env import metrics
    from mlccst_env.scenarios import load_scenario

    sc = load_scenario(name, num_robots=16)
    rng = np.random.default_rng(4)
    sites, radii = np.array(sc.sites), np.array(sc.radii)
    assert (radii > 0).any() or name == "scale"
    for _ in range(50):
        x = rng.uniform(-2, 2, (sc.num_robots, 2))
        got = K.task_distances(x, np.array(sc.groups), sites, radii)
        assert np.array_equal(got, metrics.task_distances(x, sc))


@pytest.mark.parametrize("name", ["paper", "scale", "random:3", "concave"])
def test_region_distances_kernel_is_the_numpy_oracle(name):
    """kernels.region_distances (what World.region_distances and the env's holds, in_region
    block and arrival rewards read) against world.success.region_distances, bit for bit, on
    random points and on points on the regions' edges (circles and rendezvous discs)."""
    from mlccst_env.world.success import region_distances, success_regions

    sc = load_scenario(name, num_robots=16)
    regions = success_regions(sc)
    g = np.array(sc.groups, dtype=np.int64)
    sites, radii, _ = regions
    rng = np.random.default_rng(5)
    ang = rng.uniform(-np.pi, np.pi, len(g))
    on_edge = sites[g] + radii[g][:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    for x in [on_edge, sites[g].copy(), *(rng.uniform(-2, 2, (len(g), 2)) for _ in range(30))]:
        got = K.region_distances(x, g, *regions)
        assert np.array_equal(got, region_distances(x, g, regions))
    w = World.from_scenario(sc, np.random.default_rng(0))
    d = w.region_distances(regions)
    assert np.array_equal(d, region_distances(w.positions, w.groups, regions))
    assert w.region_distances(regions) is d  # cached for this state
    w.step(np.zeros((len(g), 2)))
    assert w.region_distances(regions) is not d  # a new state
    assert w.mean_task_distance() == float(np.mean(w.task_distances()))  # numpy's bits
    with pytest.raises(InputError, match="success_regions"):
        w.region_distances(tuple(a[:1] for a in regions) if len(regions[0]) > 1 else ())


@pytest.mark.parametrize("name", ["paper", "concave", "random:3", "scale"])
def test_new_target_waypoints_are_the_roadmaps(name):
    """Roadmap.new_target_waypoints (the escape chains' waypoints: the cost-to-go of only the
    robots that do not see their target) against Roadmap.waypoints with its full table, bit
    for bit, on random targets every step, with kept and with scrambled hints."""
    sc = load_scenario(name, num_robots=12)
    w = World.from_scenario(sc, np.random.default_rng(0))
    rm = w.roadmap
    rng = np.random.default_rng(6)
    hints = np.full((12, len(rm.nodes) + 1), -1, dtype=np.int64)
    lo, hi = sc.inner_workspace
    for step in range(40):
        x = w.positions + rng.normal(0, 0.05 * (step % 4), w.positions.shape)
        targets = rng.uniform(lo, hi, (12, 2))
        if step % 3 == 0:
            targets[::2] = x[::2] + 0.01  # some robots see theirs
        if step % 5 == 4:
            hints[:] = rng.integers(-1, 40, hints.shape)  # stale hints: the same answers
        got = rm.new_target_waypoints(x, targets, hints)
        assert np.array_equal(got, rm.waypoints(x, targets)), step
    with pytest.raises(InputError, match="hints of shape"):  # the kernel would read past it
        rm.new_target_waypoints(x, targets, hints[:, :-1].copy())
    with pytest.raises(InputError, match="12 targets"):
        rm.new_target_waypoints(x, targets[:5], hints)
