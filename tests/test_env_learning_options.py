"""The env options for learned teams that finish (``los_coordination_v2``): the nominal
controller (plain or escape), sub-goal actions, the episode observation blocks and the
arrival rewards; all off by default, each checked against its definition."""

from __future__ import annotations

import numpy as np
import pytest

import mlccst_env
from mlccst_env.agents import EscapePolicy, TaskPolicy
from mlccst_env.envs.observation import CLOCK_STEPS
from mlccst_env.errors import ConfigError
from mlccst_env.world.success import SUCCESS_TOL, region_distances, success_regions
from mlccst_env.wrappers import MLCCSTShield

ALL = dict(time_left=True, in_region=True, progress_clock=True, scripted=True)


def test_the_defaults_are_unchanged():
    env = mlccst_env.parallel_env(num_robots=8)
    assert env.observation_space("robot_0").shape == (52,)
    assert env.nominal == "task" and env.action_mode == "command"
    assert env._scripted_policy is None


def test_blocks_grow_the_observation_before_the_scripted_block():
    env = mlccst_env.parallel_env(num_robots=8, **ALL)
    lay = env.obs_layout
    assert env.observation_space("robot_0").shape == (52 + 1 + 2 + 2 + 2,)
    assert lay.slice("scripted").stop == lay.dim  # a residual reads the last two entries
    obs, _ = env.reset(seed=0)
    space = env.observation_space("robot_0")
    assert all(space.contains(o) for o in obs.values())


@pytest.mark.parametrize("nominal", ["task", "escape"])
def test_a_zero_subgoal_is_the_nominal_command_exactly(nominal):
    """``action_mode="subgoal"``: action 0 commands what the nominal controller commands
    (a second controller in lockstep gives the same velocities bit for bit); another action
    moves its target."""
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, nominal=nominal,
                                               action_mode="subgoal", max_cycles=200))
    env.reset(seed=1000)
    base = env.unwrapped
    twin = (EscapePolicy if nominal == "escape" else TaskPolicy)(base.scenario)
    zero = np.zeros((8, 2))
    for _ in range(200):
        u = base.action_array_to_velocity(zero)
        assert np.array_equal(u, twin.team_action(base.world))
        moved = base.action_array_to_velocity(np.full((8, 2), 0.5))
        assert not np.array_equal(moved, u)
        env.step(dict.fromkeys(base.possible_agents, np.zeros(2)))
    assert np.array_equal(base.world.positions, base.world.positions)  # stepped 200 times
    assert base.world.steps == 200


def test_the_scripted_block_holds_the_escape_command():
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, nominal="escape", scripted=True))
    obs, _ = env.reset(seed=1000)  # its first escape starts at step 432
    base = env.unwrapped
    twin = EscapePolicy(base.scenario)
    escaped = False
    for _ in range(520):
        u = twin.team_action(base.world)
        block = np.stack([obs[a][-2:] for a in base.possible_agents])
        assert np.allclose(block, (u / base.limits.u_max).astype(np.float32))
        escaped |= twin.escaping
        obs, *_ = env.step(base.velocity_to_action(u))
    assert escaped  # the block followed the controller through an escape


def test_time_left_in_region_and_the_progress_clock():
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=400, nominal="escape",
                                               **ALL))
    obs, _ = env.reset(seed=1002)
    base = env.unwrapped
    lay, policy = base.obs_layout, TaskPolicy(base.scenario)
    regions = success_regions(base.scenario)
    best, last = base.world.task_distance(), 0
    for t in range(1, 401):
        obs, *_ = env.step(base.velocity_to_action(policy.team_action(base.world)))
        v = lay.split(np.stack([obs[a] for a in base.possible_agents]))
        assert np.allclose(v["time_left"], (400 - t) / 400)
        inside = region_distances(base.world.positions, base.world.groups,
                                  regions) <= SUCCESS_TOL
        assert np.array_equal(v["in_region"][:, 0], inside.astype(np.float32))
        assert np.allclose(v["in_region"][:, 1], inside.mean())
        d = base.world.task_distance()
        if d <= best - 0.005:
            best, last = d, t
        assert np.allclose(v["progress_clock"][:, 0], min((t - last) / CLOCK_STEPS, 3.0))
    assert last > 0 and v["progress_clock"][0, 0] > 0  # it moved, then it stalled


def test_arrival_rewards_pay_the_robots_in_their_regions():
    """Two envs, the same seed and commands: the reward difference is region_reward per
    robot in its region plus success_reward when all are."""
    kw = dict(num_robots=8, max_cycles=700)
    plain = mlccst_env.parallel_env(**kw)
    paid = mlccst_env.parallel_env(region_reward=0.5, success_reward=2.0, **kw)
    plain.reset(seed=1003)
    paid.reset(seed=1003)
    policy = TaskPolicy(plain.scenario)
    regions = success_regions(plain.scenario)
    seen = set()
    for _ in range(700):
        a = plain.velocity_to_action(policy.team_action(plain.world))
        _, r0, *_ = plain.step(a)
        _, r1, *_ = paid.step(a)
        inside = region_distances(plain.world.positions, plain.world.groups,
                                  regions) <= SUCCESS_TOL
        want = 0.5 * inside + 2.0 * inside.all()
        got = np.array([r1[k] - r0[k] for k in plain.possible_agents])
        assert np.allclose(got, want)
        seen.add((bool(inside.any()), bool(inside.all())))
    assert (True, True) in seen and (True, False) in seen  # both terms were exercised


@pytest.mark.parametrize("weight", [0.0, 0.5])
def test_progress_reward_weighs_the_progress_term(weight):
    """The same seed and commands: the weighted env pays ``weight`` times the default env's
    progress term, plus the arrival terms unchanged."""
    kw = dict(num_robots=8, max_cycles=60, region_reward=0.1, success_reward=1.0)
    plain = mlccst_env.parallel_env(**kw)
    weighted = mlccst_env.parallel_env(progress_reward=weight, **kw)
    plain.reset(seed=1004)
    weighted.reset(seed=1004)
    policy = TaskPolicy(plain.scenario)
    regions = success_regions(plain.scenario)
    moved = False
    for _ in range(60):
        a = plain.velocity_to_action(policy.team_action(plain.world))
        _, r0, *_ = plain.step(a)
        _, r1, *_ = weighted.step(a)
        inside = region_distances(plain.world.positions, plain.world.groups,
                                  regions) <= SUCCESS_TOL
        arrival = 0.1 * inside + 1.0 * inside.all()
        progress = np.array([r0[k] for k in plain.possible_agents]) - arrival
        got = np.array([r1[k] for k in plain.possible_agents])
        assert np.allclose(got, weight * progress + arrival)
        moved |= bool(np.abs(progress).max() > 0.1)
    assert moved


def test_bad_options_are_named():
    for kw, name in ((dict(nominal="smart"), "nominal"), (dict(action_mode="goal"), "action_mode"),
                     (dict(subgoal_range=-1.0), "subgoal_range"),
                     (dict(region_reward=-0.1), "region_reward"), (dict(time_left=1), "time_left"),
                     (dict(progress_reward=-1.0), "progress_reward")):
        with pytest.raises(ConfigError, match=name):
            mlccst_env.parallel_env(num_robots=8, **kw)


def test_the_reward_weights_reach_the_training_env():
    from mlccst_env.training import TrainConfig
    from mlccst_env.training.adapter import make_parallel_env

    cfg = TrainConfig(region_reward=0.05, success_reward=0.5, progress_reward=0.0)
    kw = cfg.env_kwargs()
    assert (kw["region_reward"], kw["success_reward"], kw["progress_reward"]) == (0.05, 0.5, 0.0)
    assert "progress_reward" not in TrainConfig().env_kwargs()
    base = make_parallel_env(cfg).shield.unwrapped
    assert (base.region_reward, base.success_reward, base.progress_reward) == (0.05, 0.5, 0.0)
    with pytest.raises(ConfigError, match="progress_reward"):
        TrainConfig(progress_reward=-0.5)


@pytest.mark.parametrize("mode", ["command", "subgoal"])
def test_hold_in_region_commands_arrived_robots_by_the_nominal_controller(mode):
    """With hold_in_region, an arrived robot gets the nominal command whatever its action;
    the robots still on their way get what the action commands."""
    from mlccst_env.envs.actions import to_velocity
    from mlccst_env.world.success import SUCCESS_TOL

    env = mlccst_env.parallel_env(num_robots=8, max_cycles=700, scripted=True,
                                  action_mode=mode, hold_in_region=True)
    env.reset(seed=1003)
    base = env.unwrapped
    policy = TaskPolicy(env.scenario)
    rng = np.random.default_rng(0)
    seen_held = False
    for _ in range(700):
        a = rng.uniform(-1, 1, (8, 2))
        arrived = base.region_distances() <= SUCCESS_TOL
        u = base.action_array_to_velocity(a)
        targets, waypoints = policy.plan(base.world)
        nominal = policy.command(base.world, targets, waypoints)
        if mode == "command":
            free = to_velocity(a, base.limits.u_max, base.action_scale)
        else:
            off = base.subgoal_range * a
            free = policy.command(base.world, targets + off, waypoints + off)
        np.testing.assert_allclose(u[arrived], nominal[arrived])
        if mode == "command":  # a sub-goal's robots are coupled by the consensus term
            np.testing.assert_allclose(u[~arrived], free[~arrived])
        seen_held |= bool(arrived.any() and not arrived.all())
        # drive with the nominal controller so robots arrive
        env.step(env.velocity_to_action(nominal) if mode == "command"
                 else dict.fromkeys(env.possible_agents, np.zeros(2)))
    assert seen_held
    assert mlccst_env.parallel_env(hold_in_region=True).unwrapped._scripted_policy is not None
    with pytest.raises(ConfigError, match="hold_in_region"):
        mlccst_env.parallel_env(hold_in_region=1)


def test_hold_fade_scales_the_correction_by_the_distance_to_the_region():
    """With hold_fade f, a robot at region distance d gets nominal + s (action - nominal),
    s = (d - SUCCESS_TOL) / f clipped to [0, 1]."""
    from mlccst_env.envs.actions import to_velocity
    from mlccst_env.world.success import SUCCESS_TOL

    env = mlccst_env.parallel_env(num_robots=8, max_cycles=400, scripted=True,
                                  hold_in_region=True, hold_fade=0.1)
    env.reset(seed=1003)
    base = env.unwrapped
    policy = TaskPolicy(env.scenario)
    rng = np.random.default_rng(1)
    shares = set()
    for _ in range(400):
        a = rng.uniform(-1, 1, (8, 2))
        s = np.clip((base.region_distances() - SUCCESS_TOL) / 0.1, 0.0, 1.0)
        nominal = policy.command(base.world, *policy.plan(base.world))
        free = to_velocity(a, base.limits.u_max, base.action_scale)
        np.testing.assert_allclose(base.action_array_to_velocity(a),
                                   nominal + s[:, None] * (free - nominal), atol=1e-12)
        shares |= {0 if v == 0 else 1 if v == 1 else 2 for v in s}
        env.step(env.velocity_to_action(nominal))
    assert shares == {0, 1, 2}  # held, free and faded robots were all seen
    with pytest.raises(ConfigError, match="hold_fade"):
        mlccst_env.parallel_env(hold_fade=0.1)


def test_hold_escape_commands_every_robot_by_the_escape_while_it_escapes():
    """With hold_escape, while the escape controller's plan of the state escapes a stall
    every robot gets its command whatever the actions; otherwise the actions apply."""
    from mlccst_env.agents import EscapePolicy
    from mlccst_env.envs.actions import to_velocity
    from mlccst_env.wrappers import MLCCSTShield

    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=1500, scripted=True,
                                               nominal="escape", hold_escape=True))
    env.reset(seed=1000)  # the shielded team stalls on this start (test_escape.py)
    base = env.unwrapped
    policy = EscapePolicy(base.scenario)  # its twin, planned on the same states
    rng = np.random.default_rng(2)
    seen = set()
    for _ in range(1500):
        a = rng.uniform(-1, 1, (8, 2))
        u = base.action_array_to_velocity(a)
        nominal = policy.command(base.world, *policy.plan(base.world))
        if policy.escaping:
            np.testing.assert_array_equal(u, nominal)
        else:
            np.testing.assert_array_equal(u, to_velocity(a, base.limits.u_max,
                                                         base.action_scale))
        seen.add(policy.escaping)
        env.step(base.velocity_to_action(nominal))
        if len(seen) == 2 and not policy.escaping:
            break
    assert seen == {False, True}
    with pytest.raises(ConfigError, match="hold_escape"):
        mlccst_env.parallel_env(hold_escape=True)


def test_hold_escape_reaches_the_training_env_and_its_baselines_drop_it():
    import dataclasses

    from mlccst_env.cli import build_parser
    from mlccst_env.cli.training import _config
    from mlccst_env.training import TrainConfig
    from mlccst_env.training.adapter import make_parallel_env
    from mlccst_env.training.evaluate import ACTION_OPTIONS

    cfg = TrainConfig(residual=True, nominal="escape", hold_escape=True)
    assert cfg.env_kwargs()["hold_escape"] is True
    assert make_parallel_env(cfg).shield.unwrapped.hold_escape
    assert TrainConfig.from_dict(dataclasses.asdict(cfg)).hold_escape
    assert "hold_escape" not in TrainConfig().env_kwargs()
    assert "hold_escape" in ACTION_OPTIONS  # a scripted baseline runs without it
    args = build_parser().parse_args(["train", "--residual", "--nominal", "escape",
                                      "--hold-escape"])
    assert _config(args).hold_escape
    with pytest.raises(ConfigError, match="hold_escape"):
        TrainConfig(residual=True, hold_escape=True)
