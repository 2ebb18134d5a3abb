"""The PettingZoo environment: API compliance, determinism, bad input, rendering."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test

import mlccst_env
from mlccst_env import los_coordination_v2
from mlccst_env.errors import ConfigError, InputError, MLCCSTError, ScenarioError, UnknownAgentError


def test_parallel_api():
    parallel_api_test(los_coordination_v2.parallel_env(max_cycles=40), num_cycles=50)


def test_parallel_api_unicycle_small():
    parallel_api_test(mlccst_env.parallel_env(num_robots=6, dynamics="unicycle", max_cycles=30),
                      num_cycles=40)


def test_aec_api():
    api_test(mlccst_env.env(num_robots=8, max_cycles=20), num_cycles=30)


def rollout(seed, steps=200, action_seed=7, **kw):
    env = los_coordination_v2.parallel_env(**kw)
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    out = [(obs, infos)]
    for _ in range(steps):
        acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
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
    env = los_coordination_v2.parallel_env()
    o1, _ = env.reset(seed=5)
    o2, _ = env.reset()
    o3, _ = env.reset(seed=5)
    o4, _ = env.reset()
    assert np.array_equal(o1["robot_0"], o3["robot_0"])
    assert np.array_equal(o2["robot_0"], o4["robot_0"])
    assert not np.array_equal(o1["robot_0"], o2["robot_0"])


def test_spaces_infos_state_reward_truncation():
    env = los_coordination_v2.parallel_env(max_cycles=3)
    assert env.metadata["name"] == "los_coordination_v2"
    s = env.observation_space("robot_0")
    assert s == env.observation_space("robot_39") and s.shape == (52,)
    assert s is env.observation_space("robot_0") is env.observation_spaces["robot_0"]
    a1, a2 = env.action_space("robot_1"), env.action_space("robot_2")
    assert a1 == a2 and np.all(a1.low == -1) and np.all(a1.high == 1)
    obs, infos = env.reset(seed=0)
    assert all(obs[a] in s for a in env.agents)
    assert env.state().shape == env.state_space.shape == (240,)
    info = infos["robot_0"]
    for key in ("connected", "lambda2", "subgroup_connected", "subgroup_lambda2",
                "min_robot_distance", "min_obstacle_distance", "target_distance",
                "task_distance"):
        assert key in info
    assert info["connected"] and info["lambda2"] > 0
    d0 = env.world.task_distances()
    u = env.world.targets - env.world.positions
    u = 0.1 * u / np.linalg.norm(u, axis=1, keepdims=True)  # m/s
    actions = env.velocity_to_action(u)
    assert np.allclose(actions["robot_3"], u[3] / 0.2)
    obs, rew, term, trunc, infos = env.step(actions)
    d1 = env.world.task_distances()  # v2: progress toward the task region, the metric
    assert np.allclose([rew[a] for a in env.possible_agents], (d0 - d1) / (0.033 * 0.2))
    assert [infos[a]["task_distance"] for a in env.possible_agents] == d1.tolist()
    assert not any(term.values()) and not any(trunc.values())
    env.step({})
    _, _, _, trunc, _ = env.step({})
    assert all(trunc.values()) and env.agents == []
    with pytest.raises(InputError, match="episode is over"):
        env.step({})


@pytest.mark.parametrize("scale, k", [("unit", 1.0), ("velocity", 5.0)])
def test_actions_clipped_to_the_speed_limit(scale, k):
    """(5, -5) clips to the box corner, (0.5, 1.5) to (0.5, 1) in unit actions; times u_max
    they are (0.2, -0.2) and (0.1, 0.2) m/s, scaled back to |u| = u_max = 0.2. The velocity
    scale (v0) takes the same commands in m/s."""
    env = los_coordination_v2.parallel_env(action_scale=scale)
    env.reset(seed=0)
    x0 = env.world.positions.copy()
    env.step({"robot_0": np.array([5.0, -5.0]), "robot_1": np.array([0.5, 1.5]) / k})
    assert np.allclose(env.world.positions[0], x0[0] + 0.033 * np.array([0.2, -0.2]) / np.sqrt(2))
    assert np.allclose(env.world.positions[1], x0[1] + 0.033 * np.array([0.1, 0.2]) * (
        0.2 / np.hypot(0.1, 0.2)))
    assert np.allclose(env.world.positions[2:], x0[2:])


def test_velocity_to_action_round_trip():
    from mlccst_env.envs.actions import to_velocity, velocity_to_action
    from mlccst_env.world.limits import saturate

    rng = np.random.default_rng(0)
    u = rng.uniform(-0.3, 0.3, (50, 2))  # some beyond the speed limit: saturated radially
    for scale in ("unit", "velocity"):
        back = to_velocity(velocity_to_action(u, 0.2, scale), 0.2, scale)
        np.testing.assert_allclose(back, saturate(u, 0.2), rtol=1e-15)
    assert np.abs(velocity_to_action(u, 0.2, "unit")).max() <= 1.0
    with pytest.raises(ConfigError, match="action_scale"):
        los_coordination_v2.parallel_env(action_scale="m/s")


def test_one_space_object_per_agent():
    env = los_coordination_v2.parallel_env(num_robots=8)
    spaces_ = [env.action_space(a) for a in env.possible_agents]
    assert len({id(s) for s in spaces_}) == 8
    assert len({id(env.observation_space(a)) for a in env.possible_agents}) == 8
    env.action_space("robot_0").seed(0)
    first = env.action_space("robot_1").sample()
    env.action_space("robot_0").seed(0)  # reseeding robot_0 leaves robot_1's stream alone
    assert not np.array_equal(env.action_space("robot_1").sample(), first)
    env.action_space("robot_1").seed(1)
    env.action_space("robot_2").seed(1)
    assert np.array_equal(env.action_space("robot_1").sample(),
                          env.action_space("robot_2").sample())


def test_v0_module_warns_and_takes_velocities():
    with pytest.warns(DeprecationWarning, match="los_coordination_v0 is deprecated"):
        env = mlccst_env.los_coordination_v0.parallel_env(num_robots=8, max_cycles=4)
    assert env.metadata["name"] == "los_coordination_v0" and env.action_scale == "velocity"
    assert env.action_space("robot_0").high.tolist() == pytest.approx([0.2, 0.2])
    assert mlccst_env.parallel_env is los_coordination_v2.parallel_env
    with pytest.warns(DeprecationWarning):
        aec = mlccst_env.los_coordination_v0.env(num_robots=8)
    assert aec.unwrapped.action_scale == "velocity"


def test_max_steps_is_a_deprecated_alias_of_max_cycles():
    with pytest.warns(DeprecationWarning, match="max_steps is deprecated, use max_cycles"):
        env = mlccst_env.parallel_env(num_robots=8, max_steps=7)
    assert env.max_cycles == 7
    with pytest.warns(DeprecationWarning):
        assert env.max_steps == 7
    with pytest.raises(ConfigError, match="give only max_cycles"):
        mlccst_env.parallel_env(num_robots=8, max_cycles=5, max_steps=7)
    for bad in (0, 2.5, "10", True):
        with pytest.raises(ConfigError, match="max_cycles"):
            mlccst_env.parallel_env(num_robots=8, max_cycles=bad)


def test_max_cycles_test_passes_raw_and_shielded():
    import types

    from pettingzoo.test import max_cycles_test
    from pettingzoo.utils.conversions import parallel_to_aec

    from mlccst_env.wrappers import MLCCSTShield

    max_cycles_test(los_coordination_v2)  # the module itself: every other kwarg has a default

    def shielded(max_cycles):
        return MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=max_cycles))

    max_cycles_test(types.SimpleNamespace(
        parallel_env=shielded, env=lambda max_cycles: parallel_to_aec(shielded(max_cycles))))


def test_bad_input_raises_package_errors():
    env = los_coordination_v2.parallel_env()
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
        los_coordination_v2.parallel_env(params={"warp": 1.0})
    with pytest.raises(ConfigError, match="gamma.*go to the shield"):  # a filter knob
        los_coordination_v2.parallel_env(params={"gamma": 5.0})
    with pytest.raises(ConfigError, match="dynamics"):
        los_coordination_v2.parallel_env(dynamics="hovercraft")
    with pytest.raises(ConfigError, match="render_mode"):
        los_coordination_v2.parallel_env(render_mode="ascii")


def test_scenario_file_kwarg(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('workspace = [[-1, -1], [1, 1]]\nwind = 3\n[[subgroups]]\n'
                 'behavior = "rendezvous"\nsite = [0, 0]\ncount = 3\n')
    with pytest.raises(ScenarioError, match="wind"):
        los_coordination_v2.parallel_env(scenario=str(p))
    p.write_text('workspace = [[-1, -1], [1, 1]]\n[[subgroups]]\n'
                 'behavior = "rendezvous"\nsite = [0, 0]\ncount = 3\n')
    env = los_coordination_v2.parallel_env(scenario=str(p), neighbours=4, obstacle_points=2)
    obs, _ = env.reset(seed=0)
    assert obs["robot_0"].shape == (6 + 1 + 20 + 6,)
    nb = env.obs_layout.split(obs["robot_0"])["neighbours"]
    assert np.all(nb[2:] == 0) and np.all(nb[:2, 2] == 1)  # 2 real neighbours, 2 padded
    assert np.all(env.obs_layout.split(obs["robot_0"])["obstacle_points"] == 0)


def test_render_rgb_array():
    pytest.importorskip("matplotlib")
    env = los_coordination_v2.parallel_env(render_mode="rgb_array")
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


def test_render_human_headless_draws_off_screen_and_returns_nothing():
    """Headless (the test's Agg backend), human mode renders every reset and step off-screen
    into the renderer's figure, at the world's state, opens no window and warns once."""
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")  # what a machine without a display gets
    env = los_coordination_v2.parallel_env(render_mode="human", num_robots=4, max_cycles=2)
    with pytest.warns(RuntimeWarning, match="cannot open a window"):  # said, not silent
        env.reset(seed=0)
    r = env._renderer
    assert r is not None and not r.human  # no window: the off-screen figure
    np.testing.assert_allclose(r.robots.get_offsets(), env.world.bodies)
    assert r.text.get_text() == "t = 0"
    env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    assert r.text.get_text() == "t = 1"
    np.testing.assert_allclose(r.robots.get_offsets(), env.world.bodies)
    assert env.render() is None
    env.close()


def test_held_edge_block_matches_its_oracle():
    import oracles as O

    from mlccst_env.envs.observation import held_edge_features

    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, (9, 2))
    star = np.array([[0, k] for k in range(1, 6)] + [[6, 7], [7, 8], [5, 8]])
    for edges, h in ((star, 3), (star, 1), (star[:2], 4), (np.zeros((0, 2), int), 2)):
        for step in (1.0, 0.05):  # 0.05: some margins beyond the +-10 clip
            got = held_edge_features(x, edges, h, 0.6, step)
            np.testing.assert_allclose(got, O.held_edge_features(x, edges, h, 0.6, step),
                                       atol=1e-5)
    assert np.abs(held_edge_features(x, star, 3, 0.6, 0.05)[..., 2]).max() == 10.0
    assert held_edge_features(x, None, 2, 0.6).shape == (9, 2, 4)
    assert not held_edge_features(x, None, 2, 0.6).any()


def test_held_edges_observe_the_tree_the_shield_kept():
    from mlccst_env.wrappers import MLCCSTShield

    plain = mlccst_env.parallel_env(num_robots=8, max_cycles=20)
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=20, held_edges=3))
    base = env.unwrapped
    layout = base.obs_layout
    assert layout.dim == plain.unwrapped.obs_layout.dim + 12 == 64
    assert env.observation_space("robot_0").shape == (64,)
    obs, _ = env.reset(seed=2)
    plain_obs, _ = plain.reset(seed=2)
    assert not layout.split(obs["robot_0"])["held_edges"].any()  # no tree yet at reset
    rng = np.random.default_rng(0)
    for _ in range(5):
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, *_ = env.step(actions)
        plain_obs, *_ = plain.step(actions)
    edges, x = env.last_report.edges, base.world.positions
    assert len(edges) == 7
    for i, a in enumerate(env.possible_agents):
        held = layout.split(obs[a])["held_edges"]
        partners = {int(b if a_ == i else a_) for a_, b in edges.tolist() if i in (a_, b)}
        assert int(held[:, 3].sum()) == min(3, len(partners))
        for dx, dy, margin, _ in held[held[:, 3] == 1]:
            lim = base.limits
            expect = np.clip((lim.r_comm - np.hypot(dx, dy)) / (lim.u_max * lim.dt), -10, 10)
            assert margin == pytest.approx(expect, abs=1e-4)
            j = int(np.argmin(np.linalg.norm(x - (x[i] + [dx, dy]), axis=1)))
            assert j in partners
        assert np.all(np.diff(held[held[:, 3] == 1, 2]) >= 0)  # tightest first
    low, high = env.observation_space("robot_0").low, env.observation_space("robot_0").high
    assert all(np.all((o >= low) & (o <= high)) for o in obs.values())


def test_correction_block_shows_the_shields_last_change_of_the_own_command():
    from mlccst_env.agents import TaskPolicy
    from mlccst_env.wrappers import MLCCSTShield

    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=30, held_edges=2,
                                               correction=True))
    layout = env.unwrapped.obs_layout
    assert layout.dim == 52 + 8 + 2 and layout.slice("correction") == slice(60, 62)
    obs, _ = env.reset(seed=1)
    assert not any(layout.split(o)["correction"].any() for o in obs.values())
    u_max = env.unwrapped.limits.u_max
    seen = False
    base = env.unwrapped
    policy = TaskPolicy(base.scenario, base.obs_layout)  # pushes into the shield often
    for _ in range(25):
        obs, *_ = env.step(base.velocity_to_action(policy.team_action(base.world)))
        change = (env.last_applied - env.last_nominal) / u_max
        got = np.stack([layout.split(obs[a])["correction"] for a in env.possible_agents])
        np.testing.assert_allclose(got, change, atol=1e-6)
        seen |= bool(env.last_report.corrected.any())
    assert seen  # some step had a correction to show
    with pytest.raises(ConfigError, match="correction"):
        mlccst_env.parallel_env(num_robots=8, correction="yes")


def test_info_level_basic_skips_lambda2_and_changes_nothing_else():
    """info_level="basic": the lambda2 infos are NaN, every observation, reward and other
    info is the same as at "full" (under the shield, over steps and a reset)."""
    from mlccst_env.wrappers import MLCCSTShield

    envs = [MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=20, info_level=lv))
            for lv in ("full", "basic")]
    for e in envs:
        e.reset(seed=7)
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(45):
        if not envs[0].agents:
            for e in envs:
                e.reset(seed=8)
        a = {agent: rng.uniform(-1, 1, 2) for agent in envs[0].agents}
        steps = [e.step(a) for e in envs]
        (obs_f, rew_f, _, _, inf_f), (obs_b, rew_b, _, _, inf_b) = steps
        for agent in obs_f:
            np.testing.assert_array_equal(obs_f[agent], obs_b[agent])
            assert rew_f[agent] == rew_b[agent]
            for key, v in inf_f[agent].items():
                if key in ("lambda2", "subgroup_lambda2"):
                    assert np.isnan(inf_b[agent][key]) and np.isfinite(v)
                    seen += 1
                else:
                    np.testing.assert_array_equal(inf_b[agent][key], v, err_msg=key)
    assert seen > 0
    assert np.isnan(envs[1].unwrapped.world.connectivity().lambda2)
    with pytest.raises(ConfigError, match="info_level"):
        mlccst_env.parallel_env(info_level="all")
