"""The PettingZoo shield wrapper: API compliance, flat infos from reset on, reward option,
both dynamics, both action scales."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from mlccst_env import parallel_env
from mlccst_env.errors import ConfigError, InputError, UnknownAgentError
from mlccst_env.shield.report import (
    INFO_KEYS,
    NO_STATUS,
    STATUS_CODES,
    STATUSES,
    neutral_info,
    status_name,
)
from mlccst_env.wrappers import MLCCSTShield


def make(method="mlccst", **kw):
    return MLCCSTShield(parallel_env(num_robots=8, max_cycles=40), method=method, **kw)


@pytest.mark.parametrize("method", ["mlccst", "fixed", "mccst", "none"])
def test_shielded_env_passes_parallel_api_test(method):
    parallel_api_test(make(method), num_cycles=30)


def test_status_codes_follow_the_status_table():
    assert STATUS_CODES == {s: k for k, s in enumerate(STATUSES)} and NO_STATUS == -1
    assert [status_name(k) for k in range(len(STATUSES))] == list(STATUSES)
    assert status_name(np.float32(5.0)) == "relaxed" and status_name(-1) == "reset"
    with pytest.raises(ValueError, match="not a shield status code"):
        status_name(2.5)


def _flat_numeric(info):
    return all(isinstance(v, (bool, int, float)) for v in info.values())


@pytest.mark.parametrize("method", ["mlccst", "none"])
def test_infos_are_flat_numeric_and_present_from_reset(method):
    env = make(method)
    _, infos = env.reset(seed=1)
    agents = env.unwrapped.possible_agents
    keys = set(infos[agents[0]])
    assert set(INFO_KEYS) <= keys and "shield" not in keys
    for a in agents:  # neutral values at reset, the same keys for every agent
        assert set(infos[a]) == keys and _flat_numeric(infos[a])
        assert {k: infos[a][k] for k in INFO_KEYS} == neutral_info()
    for _ in range(3):
        _, _, _, _, infos = env.step({a: np.array([1.0, 0.0]) for a in agents})
        for a in agents:
            assert set(infos[a]) == keys and _flat_numeric(infos[a])
    rep = env.last_report
    assert infos[agents[0]]["shield_status"] == STATUS_CODES[rep.status]
    assert rep.status == ("optimal" if method == "mlccst" else "unfiltered")


def test_infos_carry_the_shield_figures_and_timings_stay_on_the_wrapper():
    env = make()
    env.reset(seed=1)
    agents = env.unwrapped.possible_agents
    _, _, _, _, infos = env.step({a: np.array([1.0, 0.0]) for a in agents})
    info = infos[agents[0]]
    sh = {k: info[k] for k in INFO_KEYS}
    assert sh["shield_status"] == STATUS_CODES["optimal"] and sh["shield_spans_team"]
    assert sh["shield_num_edges"] == 7 and not sh["shield_fallback"]
    assert not any("time" in k for k in info)
    assert env.last_report.time_total > 0 and env.stats.steps == 1
    assert env.last_report.status == "optimal"  # the string stays on the wrapper's report
    np.testing.assert_array_equal(env.unwrapped.enforced_edges, env.last_report.edges)
    per_robot = [infos[a]["shield_deviation"] for a in agents]
    assert np.mean(per_robot) == pytest.approx(env.last_report.deviation)
    # every robot's shield entries are the report's robot_infos, in INFO_KEYS order, after
    # the env's own keys (the order a reset's infos have too)
    groups = env.unwrapped.world.groups
    for a, want in zip(agents, env.last_report.robot_infos(groups), strict=True):
        assert {k: infos[a][k] for k in INFO_KEYS} == want
        assert list(infos[a])[-len(INFO_KEYS):] == list(INFO_KEYS)
    _, reset_infos = env.reset(seed=2)
    assert env.last_report is None
    assert list(reset_infos[agents[0]]) == list(info)


@pytest.mark.parametrize("scale", ["unit", "velocity"])
def test_the_filtered_command_reaches_the_env_in_its_own_action_scale(scale):
    env = MLCCSTShield(parallel_env(num_robots=8, max_cycles=10, action_scale=scale))
    env.reset(seed=0)
    world = env.unwrapped.world
    bound = env.action_space("robot_0").high[0]
    for _ in range(10):
        x0 = world.positions.copy()
        env.step({a: np.array([bound, 0.3 * bound]) for a in env.possible_agents})
        np.testing.assert_allclose(world.positions - x0, world.dt * env.last_applied, atol=1e-15)
        assert np.linalg.norm(env.last_nominal, axis=1).max() == pytest.approx(0.2)


def test_correction_penalty_lowers_the_reward_by_the_robots_own_correction():
    actions = None
    rewards = []
    for c in (0.0, 2.0):
        env = make(correction_penalty=c)
        env.reset(seed=3)
        agents = env.unwrapped.possible_agents
        actions = {a: np.array([1.0, 1.0]) for a in agents}
        _, rew, _, _, infos = env.step(actions)
        rewards.append((rew, infos, env.limits.u_max))
    (r0, _, _), (r1, infos, u_max) = rewards
    for a in r0:
        expect = r0[a] - 2.0 * infos[a]["shield_deviation"] / u_max**2
        assert r1[a] == pytest.approx(expect)
    with pytest.raises(ConfigError, match="correction_penalty"):
        make(correction_penalty=-1)


def test_intervention_penalty_charges_each_corrected_robot_once():
    """-b on the reward of every robot whose own command the filter changed, nothing on the
    others; with both terms the costs add (three envs stepped in lockstep: the penalties do
    not change the dynamics)."""
    envs = [make(correction_penalty=c, intervention_penalty=b)
            for c, b in ((0.0, 0.0), (0.0, 0.5), (2.0, 0.5))]
    for env in envs:
        env.reset(seed=3)
    agents = envs[0].unwrapped.possible_agents
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(40):
        actions = {a: rng.uniform(-1, 1, 2) for a in agents}
        (_, r0, _, _, _), (_, r1, _, _, infos), (_, r2, _, _, _) = (e.step(actions)
                                                                    for e in envs)
        corrected = {a for a in agents if infos[a]["shield_corrected"]}
        for a in agents:
            assert r1[a] == pytest.approx(r0[a] - 0.5 * (a in corrected))
            assert r2[a] == pytest.approx(
                r1[a] - 2.0 * infos[a]["shield_deviation"] / envs[0].limits.u_max**2)
        checked += 0 < len(corrected) < len(agents)
    assert checked  # some step had corrected and uncorrected robots
    for bad in (-1, float("nan"), True, "1"):
        with pytest.raises(ConfigError, match="intervention_penalty"):
            make(intervention_penalty=bad)


def test_world_parameters_must_go_to_the_env():
    with pytest.raises(ConfigError, match="r_comm"):
        make(r_comm=1.0)


def test_bad_actions_are_refused_before_the_filter():
    env = make()
    with pytest.raises(InputError, match="before reset"):
        env.step({})
    assert env.filter.calls == 0
    env.reset(seed=0)
    agents = env.unwrapped.possible_agents
    with pytest.raises(InputError, match="shape"):
        env.step({agents[0]: np.zeros(3)})
    with pytest.raises(InputError, match="non-finite"):
        env.step({agents[0]: np.array([np.nan, 0.0])})
    with pytest.raises(UnknownAgentError, match="robot_99"):
        env.step({"robot_99": np.zeros(2)})
    assert env.filter.calls == 0
    while env.agents:
        env.step({})
    calls = env.filter.calls
    with pytest.raises(InputError, match="episode is over"):
        env.step({})
    assert env.filter.calls == calls  # refused after truncation without running the filter


def test_unicycle_env_is_filtered_too():
    env = MLCCSTShield(parallel_env(num_robots=8, max_cycles=20, dynamics="unicycle"))
    env.reset(seed=0)
    agents = env.unwrapped.possible_agents
    for _ in range(20):
        _, _, _, _, infos = env.step({a: np.array([1.0, 0.5]) for a in agents})
    assert env.stats.fallbacks == 0 and env.stats.collisions == 0
    assert infos[agents[0]]["connected"]
    # the figures are the bodies', not the look-ahead points'
    world = env.unwrapped.world
    c = world.bodies
    d = np.linalg.norm(c[:, None] - c[None], axis=2) + 9 * np.eye(len(c))
    assert infos[agents[0]]["min_robot_distance"] == pytest.approx(d.min())
    assert not np.allclose(c, world.positions)


def test_render_draws_the_kept_tree():
    env = MLCCSTShield(parallel_env(num_robots=8, max_cycles=5, render_mode="rgb_array"))
    env.reset(seed=0)
    agents = env.unwrapped.possible_agents
    env.step({a: np.zeros(2) for a in agents})
    frame = env.render()
    red = (frame[..., 0] > 180) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
    assert frame.ndim == 3 and red.sum() > 20
