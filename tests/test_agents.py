"""Scripted policies: both call shapes, and the unfiltered task rollout (measured)."""

import time

import numpy as np
import pytest

from mlccst_env.agents import RandomPolicy, TaskPolicy, ZeroPolicy
from mlccst_env.envs.observation import ObservationLayout, build_observations
from mlccst_env.errors import InputError
from mlccst_env.scenarios import load_scenario
from mlccst_env.world import World


def test_no_filter_rollout_halves_task_distance_per_subgroup():
    sc = load_scenario("paper")
    world = World.from_scenario(sc, np.random.default_rng(0))
    policy = TaskPolicy(sc)
    d0 = world.task_distance(per_subgroup=True)
    lost = 0
    t0 = time.perf_counter()
    for k in range(1500):
        u = policy.team_action(world)
        assert np.all(np.linalg.norm(u, axis=1) <= sc.limits.u_max + 1e-12)
        world.step(u)
        if k % 10 == 0:
            lost += not world.connectivity().connected
    d1 = world.task_distance(per_subgroup=True)
    print(f"\nno-filter rollout, 1500 steps in {time.perf_counter() - t0:.1f} s")
    for g in range(sc.num_subgroups):
        print(f"  subgroup {g} ({sc.subgroups[g].behavior.value}): initial {d0[g]:.3f} m, "
              f"final {d1[g]:.4f} m")
    print(f"  global LOS graph disconnected at {lost}/150 sampled steps")
    assert np.all(d1 <= 0.5 * d0)
    assert lost > 0  # without a filter the team does lose LOS connectivity on the way


def test_per_agent_predict_matches_team_action_with_full_neighbourhood():
    sc = load_scenario("paper", num_robots=12)
    world = World.from_scenario(sc, np.random.default_rng(2))
    layout = ObservationLayout(sc.num_subgroups, neighbours=11, obstacle_points=4)
    policy = TaskPolicy(sc, layout)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs = build_observations(world, layout)
        u_team = policy.team_action(world)
        u_obs, state = policy.predict(obs)  # env actions: velocity / u_max
        assert state is None and u_obs.dtype == np.float32 and u_obs.shape == (12, 2)
        assert np.allclose(u_obs * sc.limits.u_max, u_team, atol=1e-6)
        one, _ = policy.predict(obs[3], deterministic=True)
        assert one.shape == (2,) and np.allclose(one, u_obs[3])
        world.step(u_team + rng.normal(0, 0.05, (12, 2)))
    d, _ = policy.predict({"robot_0": obs[0], "robot_5": obs[5]})
    assert set(d) == {"robot_0", "robot_5"} and np.allclose(d["robot_5"], u_obs[5])
    with pytest.raises(InputError, match="observation must have shape"):
        policy.predict(np.zeros(7))


def test_zero_and_random_policies():
    sc = load_scenario("paper")
    world = World.from_scenario(sc, np.random.default_rng(0))
    obs = build_observations(world, ObservationLayout(4))
    assert np.all(ZeroPolicy(sc).team_action(world) == 0)
    assert np.all(ZeroPolicy(sc).predict(obs)[0] == 0)
    a = RandomPolicy(sc, seed=1).team_action(world)
    b = RandomPolicy(sc, seed=1).team_action(world)
    assert np.array_equal(a, b) and np.all(np.abs(a) <= sc.limits.u_max)
    assert RandomPolicy(sc, seed=1).predict(obs[0])[0].shape == (2,)
    unit = RandomPolicy(sc, seed=1).predict(obs)[0]
    vel = RandomPolicy(sc, seed=1, action_scale="velocity").predict(obs)[0]
    assert np.abs(unit).max() <= 1 and np.abs(unit).max() > 0.5
    np.testing.assert_allclose(vel, unit * sc.limits.u_max, rtol=1e-6)


def test_the_compiled_task_law_is_the_numpy_law_bit_for_bit():
    """``TaskPolicy.command`` runs ``kernels.task_command``; oracle: the numpy law it
    replaced (``tests/oracles.py``), on shielded rollout states of both behaviours (robots at
    their targets included), random targets and waypoints, and no edges."""
    import oracles

    import mlccst_env
    from mlccst_env.agents import EscapePolicy
    from mlccst_env.wrappers import MLCCSTShield

    rng = np.random.default_rng(0)
    checked = 0
    for scenario, n in (("paper", 8), ("paper", 16), ("random:3", 8)):
        env = MLCCSTShield(mlccst_env.parallel_env(scenario=scenario, num_robots=n,
                                                   max_cycles=250))
        env.reset(seed=1)
        base = env.unwrapped
        pol = EscapePolicy(base.scenario)
        rz = np.array([g.behavior.value == "rendezvous" for g in base.scenario.subgroups])
        for _ in range(250):
            w = base.world
            targets, wp = pol.plan(w)
            cases = [(targets, wp), (targets, targets),  # the second: every robot "arrived"
                     (rng.uniform(-1, 1, (n, 2)), rng.uniform(-1, 1, (n, 2)))]
            for tg, way in cases:
                got = pol.command(w, tg, way)
                want = oracles.task_command(w.positions, tg, way, np.asarray(w.groups), rz,
                                            w.los_edges(), pol.k_p, pol.k_c, pol.u_max)
                np.testing.assert_array_equal(got, want)
                checked += 1
            env.step(base.velocity_to_action(pol.command(w, targets, wp)))
    assert checked == 3 * 3 * 250
    from mlccst_env import kernels

    x = rng.uniform(-1, 1, (5, 2))
    args = (x, x[::-1].copy(), x + 0.1, np.zeros(5, dtype=np.int64), np.ones(1, dtype=bool))
    np.testing.assert_array_equal(  # no edges: no consensus
        kernels.task_command(*args, np.zeros((0, 2), dtype=np.int64), 2.0, 1.0, 0.2),
        oracles.task_command(*args, np.zeros((0, 2), dtype=np.int64), 2.0, 1.0, 0.2))
