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
    lo = world.workspace[0] + world.params.r_wall
    hi = world.workspace[1] - world.params.r_wall
    assert np.allclose(world.positions, [lo[0], hi[1]])
    with pytest.raises(InputError, match=r"\(40, 2\)"):
        world.step(np.zeros((39, 2)))
    with pytest.raises(InputError, match="non-finite"):
        world.step(np.full((40, 2), np.nan))


def test_connectivity_matches_graph_module(world):
    rng = np.random.default_rng(1)
    for _ in range(30):
        world.step(rng.uniform(-0.2, 0.2, (40, 2)) * 5)
        c = world.connectivity()
        assert world.connectivity() is c  # cached until the next step
        e = graph.los_edges(world.positions, world.obstacles, 0.5)
        assert np.array_equal(world.los_edges(), e)
        flags, lam = graph.subgroup_connectivity(world.groups, e)
        assert c.connected == graph.is_connected(40, e)
        assert c.lambda2 == graph.algebraic_connectivity(40, e)
        assert c.subgroup_connected == tuple(bool(f) for f in flags)
        assert c.subgroup_lambda2 == tuple(float(v) for v in lam)
        assert c.min_obstacle_distance == pytest.approx(world.obstacles.distance(
            world.positions).min())
        assert c.num_edges == len(e)


def test_unicycle_world_and_samples():
    sc = load_scenario("paper", num_robots=8)
    w = World.from_scenario(sc, np.random.default_rng(0), dynamics="unicycle")
    x0 = w.positions.copy()
    w.step(np.full((8, 2), 0.1))
    assert np.allclose(w.positions, x0 + 0.033 * 0.1)  # exact look-ahead mapping
    s = w.obstacle_samples
    assert s is w.obstacle_samples and s.shape[1] == 2
    assert np.allclose(sc.obstacles.distance(s), 0.0)


def test_waypoints_lead_around_obstacles(world):
    wp = world.waypoints()
    assert not world.obstacles.segments_occluded(world.positions, wp).any()
    blocked = world.obstacles.segments_occluded(world.positions, world.targets)
    assert blocked.any() and not np.allclose(wp[blocked], world.targets[blocked])
