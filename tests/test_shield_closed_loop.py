"""Closed loop on the built-in scenario: the guarantees hold in the *simulated* system.

N = 40, 1,500 steps, scripted nominal policy. Checked at every step by exact geometry.
"""

import numpy as np
import pytest

from mlccst_env import parallel_env
from mlccst_env.agents import TaskPolicy
from mlccst_env.wrappers import MLCCSTShield

STEPS = 1500


def run(method, dynamics="single_integrator", steps=STEPS):
    env = MLCCSTShield(parallel_env(scenario="paper", dynamics=dynamics, max_cycles=steps),
                       method=method)
    env.reset(seed=0)
    base = env.unwrapped
    world, params = base.world, base.limits
    policy = TaskPolicy(base.scenario)
    out = {"collisions": 0, "edge_failures": 0, "disconnected": 0, "fallbacks": 0,
           "perturbation": 0.0, "min_robot": np.inf, "min_obstacle": np.inf}
    for _ in range(steps):
        u_hat = policy.team_action(world)
        _, _, _, _, infos = env.step(base.velocity_to_action(u_hat))
        rep = env.last_report
        x = world.bodies  # the guarantees are the bodies' (the positions for the integrator)
        info = infos["robot_0"]
        out["min_robot"] = min(out["min_robot"], info["min_robot_distance"])
        out["min_obstacle"] = min(out["min_obstacle"], info["min_obstacle_distance"])
        out["collisions"] += int(info["min_robot_distance"] < params.r_safe
                                 or info["min_obstacle_distance"] < params.r_obs)
        out["disconnected"] += int(not (info["connected"] and info["all_subgroups_connected"]))
        out["fallbacks"] += int(rep.fallback)
        out["perturbation"] += rep.deviation / steps
        if len(rep.edges):  # the edges enforced at this step, at the state they led to
            xi, xj = x[rep.edges[:, 0]], x[rep.edges[:, 1]]
            bad = np.linalg.norm(xi - xj, axis=1) > params.r_comm
            if method in ("mlccst", "fixed"):
                bad |= world.obstacles.segments_occluded(xi, xj)
            out["edge_failures"] += int(bad.sum())
    out["task_distance"] = world.task_distance()
    out["stats"] = env.stats.as_dict()
    return out


@pytest.mark.expensive
@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_mlccst_keeps_safety_and_los_connectivity_at_every_step(dynamics):
    r = run("mlccst", dynamics)
    print(dynamics, {k: v for k, v in r.items() if k != "stats"}, r["stats"]["status_counts"])
    assert r["collisions"] == 0
    assert r["min_robot"] >= 0.04 and r["min_obstacle"] >= 0.04
    assert r["edge_failures"] == 0
    assert r["disconnected"] == 0
    assert r["fallbacks"] == 0
    assert r["task_distance"] < 0.25  # and the tasks still get done


@pytest.fixture(scope="module")
def mlccst_run():
    return run("mlccst")


@pytest.mark.expensive
def test_mccst_is_safe_but_loses_los_connectivity():
    r = run("mccst")
    assert r["collisions"] == 0 and r["fallbacks"] == 0
    assert r["disconnected"] > 0  # obstacles cut its range-only edges (the paper's Fig. 1)


@pytest.mark.expensive
def test_fixed_keeps_connectivity_with_more_perturbation(mlccst_run):
    r = run("fixed")
    assert r["collisions"] == 0 and r["disconnected"] == 0 and r["edge_failures"] == 0
    assert r["perturbation"] > mlccst_run["perturbation"]
    assert r["task_distance"] > mlccst_run["task_distance"]
