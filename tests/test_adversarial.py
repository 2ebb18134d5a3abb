"""Closed loop with adversarial nominal commands on hard maps: the bodies stay safe and every
enforced edge stays in range and in line of sight, checked by exact geometry on the saved
trajectory (``trajectory.npz`` arrays), for unicycles and the single integrator."""

import numpy as np
import pytest

from mlccst_env.agents import RandomHeadingPolicy, ScatterPolicy, TowardObstaclesPolicy
from mlccst_env.experiments import RolloutConfig, run_rollout
from mlccst_env.geometry import GEOM_TOL
from mlccst_env.scenarios import load_scenario

POLICIES = {"toward_obstacles": TowardObstaclesPolicy, "scatter": ScatterPolicy,
            "random": lambda sc: RandomHeadingPolicy(sc, seed=3)}


def new_violations(traj, scenario):
    """Violations of the bodies at every step t >= 1 that were not there at t - 1."""
    lim, obs = scenario.limits, scenario.obstacles
    bodies, tree = traj["bodies"], traj["tree_edges"]
    counts = {"pair": 0, "obstacle": 0, "range": 0, "los": 0}
    prev = None
    for t in range(1, len(bodies)):
        c = bodies[t]
        d = np.linalg.norm(c[:, None] - c[None], axis=2) + 9 * np.eye(len(c))
        pair = d < lim.r_safe - GEOM_TOL
        near = obs.distance(c) < lim.r_obs - GEOM_TOL
        e = tree[t - 1]
        e = e[(e >= 0).all(axis=1)]  # the edges enforced at step t, at the state they led to
        far = np.linalg.norm(c[e[:, 0]] - c[e[:, 1]], axis=1) > lim.r_comm + GEOM_TOL
        blocked = obs.segments_occluded(c[e[:, 0]], c[e[:, 1]])
        was_pair = prev[0] if prev is not None else np.zeros_like(pair)
        was_near = prev[1] if prev is not None else np.zeros_like(near)
        counts["pair"] += int((pair & ~was_pair).sum() // 2)
        counts["obstacle"] += int((near & ~was_near).sum())
        counts["range"] += int(far.sum())
        counts["los"] += int(blocked.sum())
        prev = (pair, near)
    return counts


@pytest.mark.expensive
@pytest.mark.parametrize("scenario", ["narrow_doors", "concave"])
@pytest.mark.parametrize("policy", sorted(POLICIES))
def test_unicycle_bodies_never_break_a_limit(scenario, policy):
    sc = load_scenario(scenario)
    cfg = RolloutConfig(scenario=scenario, dynamics="unicycle", steps=300, seed=1,
                        animation=False)
    res = run_rollout(cfg, policy=POLICIES[policy](sc), progress=False)
    traj = res.trajectory
    assert traj["bodies"].shape == traj["positions"].shape
    assert traj["headings"].shape == traj["positions"].shape[:2]
    assert not np.allclose(traj["bodies"], traj["positions"])  # bodies are l behind
    assert new_violations(traj, sc) == {"pair": 0, "obstacle": 0, "range": 0, "los": 0}
    agg = res.summary["aggregates"]
    assert agg["collision_steps"] == 0 and agg["disconnected_steps"] == 0
    assert agg["min_robot_distance"] >= sc.limits.r_safe - GEOM_TOL  # infos: body distances
    # the commands were really adversarial: the filter changed most of them
    pert = np.linalg.norm(traj["applied"] - traj["nominal"], axis=2)
    assert np.mean(pert > 1e-3) > 0.2


@pytest.mark.expensive
@pytest.mark.parametrize("scenario", ["narrow_doors", "concave", "cluttered"])
def test_single_integrator_never_breaks_a_limit(scenario):
    sc = load_scenario(scenario)
    cfg = RolloutConfig(scenario=scenario, steps=200, seed=2, animation=False)
    res = run_rollout(cfg, policy=POLICIES["toward_obstacles"](sc), progress=False)
    assert new_violations(res.trajectory, sc) == {"pair": 0, "obstacle": 0, "range": 0,
                                                  "los": 0}
    assert res.summary["aggregates"]["fallbacks"] == 0


def test_the_violation_counter_sees_violations():
    """The oracle of the tests above counts what the unfiltered system does."""
    sc = load_scenario("concave")
    cfg = RolloutConfig(scenario="concave", method="none", steps=150, seed=1, animation=False)
    res = run_rollout(cfg, policy=TowardObstaclesPolicy(sc), progress=False)
    traj = dict(res.trajectory)
    rng = np.random.default_rng(0)
    traj["tree_edges"] = np.tile(np.array([[0, 6], [6, 11]]), (len(traj["applied"]), 1, 1))
    traj["tree_edges"][:, 1] = rng.integers(0, sc.num_robots, 2)
    counts = new_violations(traj, sc)
    assert counts["obstacle"] > 0 and counts["los"] + counts["range"] > 0
