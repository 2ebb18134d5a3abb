"""The PettingZoo environment: API compliance, determinism, bad input, rendering."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

import mlccst_env
from mlccst_env import los_coordination_v0
from mlccst_env.errors import ConfigError, InputError, MLCCSTError, ScenarioError, UnknownAgentError


def test_parallel_api():
    parallel_api_test(los_coordination_v0.parallel_env(max_steps=40), num_cycles=50)


def test_parallel_api_unicycle_small():
    parallel_api_test(mlccst_env.parallel_env(num_robots=6, dynamics="unicycle", max_steps=30),
                      num_cycles=40)


def test_aec_api():
    api_test(mlccst_env.env(num_robots=8, max_steps=20), num_cycles=30)


def rollout(seed, steps=200, action_seed=7, **kw):
    env = los_coordination_v0.parallel_env(**kw)
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    out = [(obs, infos)]
    for _ in range(steps):
        acts = {a: rng.uniform(-0.2, 0.2, 2).astype(np.float32) for a in env.agents}
        out.append(env.step(acts))
    return out


def same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return type(a) is type(b) and a == b


def test_determinism_exact_over_200_steps():
    a, b = rollout(3), rollout(3)
    assert same(a, b)
    c = rollout(4)
    assert not same(a[0][0], c[0][0])
    assert not same(a[-1][1], c[-1][1])


def test_reset_without_seed_continues_generator():
    env = los_coordination_v0.parallel_env()
    o1, _ = env.reset(seed=5)
    o2, _ = env.reset()
    o3, _ = env.reset(seed=5)
    o4, _ = env.reset()
    assert np.array_equal(o1["robot_0"], o3["robot_0"])
    assert np.array_equal(o2["robot_0"], o4["robot_0"])
    assert not np.array_equal(o1["robot_0"], o2["robot_0"])


def test_spaces_infos_state_reward_truncation():
    env = los_coordination_v0.parallel_env(max_steps=3)
    assert env.metadata["name"] == "los_coordination_v0"
    s = env.observation_space("robot_0")
    assert s is env.observation_space("robot_39") and s.shape == (52,)
    assert env.action_space("robot_1") is env.action_space("robot_2")
    obs, infos = env.reset(seed=0)
    assert all(obs[a] in s for a in env.agents)
    assert env.state().shape == env.state_space.shape == (240,)
    info = infos["robot_0"]
    for key in ("connected", "lambda2", "subgroup_connected", "subgroup_lambda2",
                "min_robot_distance", "min_obstacle_distance", "target_distance"):
        assert key in info
    assert info["connected"] and info["lambda2"] > 0
    d0 = env.world.target_distances()
    u = env.world.targets - env.world.positions
    u = 0.1 * u / np.linalg.norm(u, axis=1, keepdims=True)
    obs, rew, term, trunc, infos = env.step({a: u[i] for i, a in enumerate(env.agents)})
    d1 = env.world.target_distances()
    assert np.allclose([rew[a] for a in env.possible_agents], (d0 - d1) / (0.033 * 0.2))
    assert not any(term.values()) and not any(trunc.values())
    env.step({})
    _, _, _, trunc, _ = env.step({})
    assert all(trunc.values()) and env.agents == []
    with pytest.raises(InputError, match="episode is over"):
        env.step({})


def test_actions_clipped_to_the_speed_limit():
    env = los_coordination_v0.parallel_env()
    env.reset(seed=0)
    x0 = env.world.positions.copy()
    env.step({"robot_0": np.array([5.0, -5.0]), "robot_1": np.array([0.1, 0.3])})
    # the box clips to (0.2, -0.2), whose norm 0.283 is then scaled back to u_max = 0.2
    assert np.allclose(env.world.positions[0], x0[0] + 0.033 * np.array([0.2, -0.2]) / np.sqrt(2))
    assert np.allclose(env.world.positions[1], x0[1] + 0.033 * np.array([0.1, 0.2]) * (
        0.2 / np.hypot(0.1, 0.2)))
    assert np.allclose(env.world.positions[2:], x0[2:])


def test_bad_input_raises_package_errors():
    env = los_coordination_v0.parallel_env()
    with pytest.raises(InputError, match="before reset"):
        env.step({"robot_0": np.zeros(2)})
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"action of robot_3 must have shape \(2,\)"):
        env.step({"robot_3": np.zeros(3)})
    with pytest.raises(InputError, match="robot_2 has a non-finite entry"):
        env.step({"robot_2": np.array([np.nan, 0.0])})
    with pytest.raises(InputError, match="robot_2 has a non-finite entry"):
        env.step({"robot_2": np.array([0.0, np.inf])})
    with pytest.raises(UnknownAgentError, match="unknown agent 'robot_99'") as exc:
        env.step({"robot_99": np.zeros(2)})
    assert isinstance(exc.value, MLCCSTError) and isinstance(exc.value, KeyError)
    with pytest.raises(UnknownAgentError, match="drone_1"):
        env.observation_space("drone_1")
    with pytest.raises(ConfigError, match="unknown world limit.*warp"):
        los_coordination_v0.parallel_env(params={"warp": 1.0})
    with pytest.raises(ConfigError, match="gamma.*go to the shield"):  # a filter knob
        los_coordination_v0.parallel_env(params={"gamma": 5.0})
    with pytest.raises(ConfigError, match="dynamics"):
        los_coordination_v0.parallel_env(dynamics="hovercraft")
    with pytest.raises(ConfigError, match="render_mode"):
        los_coordination_v0.parallel_env(render_mode="ascii")


def test_scenario_file_kwarg(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('workspace = [[-1, -1], [1, 1]]\nwind = 3\n[[subgroups]]\n'
                 'behavior = "rendezvous"\nsite = [0, 0]\ncount = 3\n')
    with pytest.raises(ScenarioError, match="wind"):
        los_coordination_v0.parallel_env(scenario=str(p))
    p.write_text('workspace = [[-1, -1], [1, 1]]\n[[subgroups]]\n'
                 'behavior = "rendezvous"\nsite = [0, 0]\ncount = 3\n')
    env = los_coordination_v0.parallel_env(scenario=str(p), neighbours=4, obstacle_points=2)
    obs, _ = env.reset(seed=0)
    assert obs["robot_0"].shape == (6 + 1 + 20 + 6,)
    nb = env.obs_layout.split(obs["robot_0"])["neighbours"]
    assert np.all(nb[2:] == 0) and np.all(nb[:2, 2] == 1)  # 2 real neighbours, 2 padded
    assert np.all(env.obs_layout.split(obs["robot_0"])["obstacle_points"] == 0)


def test_render_rgb_array():
    pytest.importorskip("matplotlib")
    env = los_coordination_v0.parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (420, 640, 3) and frame.dtype == np.uint8

    def red(f):
        return int(np.sum((f[..., 0] > 230) & (f[..., 1] < 30) & (f[..., 2] < 30)))

    black = np.sum(frame.sum(axis=2) < 30)
    assert black > 0.03 * frame.shape[0] * frame.shape[1]  # the obstacles
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20
    env.enforced_edges = env.world.los_edges()[:20]
    frame2 = env.render()
    assert red(frame2) > red(frame) + 100
    env.close()


def test_render_human_headless_does_not_crash():
    pytest.importorskip("matplotlib")
    env = los_coordination_v0.parallel_env(render_mode="human", num_robots=4, max_steps=2)
    env.reset(seed=0)
    env.step({})
    env.close()
