"""World: stepping, workspace clipping, cached connectivity figures."""

import numpy as np
import pytest

from mlccst_env import graph
from mlccst_env.errors import InputError
from mlccst_env.scenarios import load_scenario
from mlccst_env.world import World


@pytest.fixture
def world():
    return World.from_scenario(load_scenario("paper"), np.random.default_rng(0))


def test_step_and_clip(world):
    x0 = world.positions.copy()
    u = np.full((40, 2), 0.1)
    world.step(u)
    assert np.allclose(world.positions, x0 + 0.033 * u)
    for _ in range(2000):
        world.step(np.tile([-0.2, 0.2], (40, 1)))
    lo = world.workspace[0] + world.limits.r_wall
    hi = world.workspace[1] - world.limits.r_wall
    assert np.allclose(world.positions, [lo[0], hi[1]])
    with pytest.raises(InputError, match=r"\(40, 2\)"):
        world.step(np.zeros((39, 2)))
    with pytest.raises(InputError, match="non-finite"):
        world.step(np.full((40, 2), np.nan))


def _brute_lambda2(adj: np.ndarray) -> float:
    """Oracle: lambda_2 of a dense adjacency, 0 for a disconnected (or 1-vertex) graph."""
    n = len(adj)
    if n <= 1:
        return 0.0
    lap = np.diag(adj.sum(1)) - adj
    vals = np.linalg.eigvalsh(lap)
    reach = np.linalg.matrix_power(adj + np.eye(n), n) > 0  # transitive closure
    return float(vals[1]) if reach.all() else 0.0


def test_connectivity_matches_brute_force(world):
    rng = np.random.default_rng(1)
    for _ in range(30):
        world.step(rng.uniform(-0.2, 0.2, (40, 2)) * 5)
        c = world.connectivity()
        assert world.connectivity() is c  # cached until the next step
        x = world.positions
        e = graph.los_edges(x, world.obstacles, 0.5)
        assert np.array_equal(world.los_edges(), e)
        # oracle: all pairs within range whose segment misses every obstacle, by brute force
        adj = np.zeros((40, 40))
        for i in range(40):
            for j in range(i + 1, 40):
                if np.linalg.norm(x[i] - x[j]) <= 0.5 and not world.obstacles.segments_occluded(
                        x[i:i + 1], x[j:j + 1])[0]:
                    adj[i, j] = adj[j, i] = 1.0
        assert c.num_edges == int(adj.sum() / 2)
        lam = _brute_lambda2(adj)
        assert c.connected == (lam > 0)
        assert c.lambda2 == pytest.approx(lam, abs=1e-9)
        for g in range(4):
            m = np.flatnonzero(world.groups == g)
            lam_g = _brute_lambda2(adj[np.ix_(m, m)])
            assert c.subgroup_connected[g] == (lam_g > 0)
            assert c.subgroup_lambda2[g] == pytest.approx(lam_g, abs=1e-9)
        assert c.min_obstacle_distance == pytest.approx(world.obstacles.distance(x).min())


def test_unicycle_world_and_samples():
    sc = load_scenario("paper", num_robots=8)
    w = World.from_scenario(sc, np.random.default_rng(0), dynamics="unicycle")
    x0, c0, th0 = w.positions.copy(), w.bodies.copy(), w.headings.copy()
    # sampled starts are valid for the bodies; points are l ahead of them
    assert sc.check_positions(c0) is None
    h0 = np.stack([np.cos(th0), np.sin(th0)], 1)
    np.testing.assert_allclose(x0, c0 + 0.05 * h0)
    u = np.random.default_rng(1).uniform(-0.2, 0.2, (8, 2))
    u *= 0.2 / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 0.2)  # |u| <= u_max
    w.step(u)
    # the body moves exactly dt (u . h) h; the point exactly sideways, at most 0.44 mm short
    v = np.einsum("ik,ik->i", u, h0)
    np.testing.assert_allclose(w.bodies, c0 + 0.033 * v[:, None] * h0, atol=1e-15)
    n0 = np.stack([-h0[:, 1], h0[:, 0]], 1)
    err = w.positions - (x0 + 0.033 * u)
    np.testing.assert_allclose(np.einsum("ik,ik->i", err, n0), 0.0, atol=1e-15)
    assert np.all(np.einsum("ik,ik->i", err, h0) <= 1e-15)
    assert np.linalg.norm(err, axis=1).max() <= 0.05 * (1 - np.cos(np.arcsin(0.033 * 0.2 / 0.05)))
    assert w.dynamics.last_clipped == 0
    s = w.obstacle_samples
    assert s is w.obstacle_samples and s.shape[1] == 2
    assert np.allclose(sc.obstacles.distance(s), 0.0)


def test_a_state_whose_bodies_are_unsafe_is_refused_naming_the_robots():
    from mlccst_env.errors import ScenarioError

    sc = load_scenario("paper", num_robots=8)
    w = World.from_scenario(sc, np.random.default_rng(0), dynamics="unicycle")
    x, th = w.positions.copy(), w.headings.copy()
    th[3] = np.arctan2(*(w.bodies[2] - x[3])[::-1])  # body 3 moved onto body 2
    x[3] = w.bodies[2] + 0.05 * np.array([np.cos(th[3]), np.sin(th[3])])
    with pytest.raises(ScenarioError, match="robots 2 and 3 are too close"):
        World(sc, x, th, "unicycle")
    inside = w.positions.copy()
    inside[5] = [-0.2, 0.0]  # inside the middle box of the door column
    with pytest.raises(ScenarioError, match="robot 5 .* inside an obstacle"):
        World(sc, inside, None, "single_integrator")


def test_waypoints_lead_around_obstacles(world):
    wp = world.waypoints()
    assert not world.obstacles.segments_occluded(world.positions, wp).any()
    blocked = world.obstacles.segments_occluded(world.positions, world.targets)
    assert blocked.any() and not np.allclose(wp[blocked], world.targets[blocked])
