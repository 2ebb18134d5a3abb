"""The PettingZoo shield wrapper: API compliance, infos, reward option, both dynamics."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from mlccst_env import parallel_env
from mlccst_env.errors import ConfigError, InputError, UnknownAgentError
from mlccst_env.wrappers import MLCCSTShield


def make(method="mlccst", **kw):
    return MLCCSTShield(parallel_env(num_robots=8, max_steps=40), method=method, **kw)


@pytest.mark.parametrize("method", ["mlccst", "fixed", "mccst", "none"])
def test_shielded_env_passes_parallel_api_test(method):
    parallel_api_test(make(method), num_cycles=30)


def test_infos_carry_the_shield_figures_and_timings_stay_on_the_wrapper():
    env = make()
    env.reset(seed=1)
    agents = env.unwrapped.possible_agents
    _, _, _, _, infos = env.step({a: np.array([0.2, 0.0]) for a in agents})
    sh = infos[agents[0]]["shield"]
    assert set(sh) == {"status", "intervened", "deviation", "spans_team", "spans_subgroup",
                       "lambda2", "backtracks"}
    assert sh["status"] == "optimal" and sh["spans_team"]
    assert not any("time" in k for k in sh)
    assert env.last_report.time_total > 0 and env.stats.steps == 1
    np.testing.assert_array_equal(env.unwrapped.enforced_edges, env.last_report.edges)
    per_robot = [infos[a]["shield"]["deviation"] for a in agents]
    assert np.mean(per_robot) == pytest.approx(env.last_report.deviation)


def test_correction_penalty_lowers_the_reward_by_the_robots_own_correction():
    actions = None
    rewards = []
    for c in (0.0, 2.0):
        env = make(correction_penalty=c)
        env.reset(seed=3)
        agents = env.unwrapped.possible_agents
        actions = {a: np.array([0.2, 0.2]) for a in agents}
        _, rew, _, _, infos = env.step(actions)
        rewards.append((rew, infos, env.limits.u_max))
    (r0, _, _), (r1, infos, u_max) = rewards
    for a in r0:
        expect = r0[a] - 2.0 * infos[a]["shield"]["deviation"] / u_max**2
        assert r1[a] == pytest.approx(expect)
    with pytest.raises(ConfigError, match="correction_penalty"):
        make(correction_penalty=-1)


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
    env = MLCCSTShield(parallel_env(num_robots=8, max_steps=20, dynamics="unicycle"))
    env.reset(seed=0)
    agents = env.unwrapped.possible_agents
    for _ in range(20):
        _, _, _, _, infos = env.step({a: np.array([0.2, 0.1]) for a in agents})
    assert env.stats.fallbacks == 0 and env.stats.collisions == 0
    assert infos[agents[0]]["connected"]
    # the figures are the bodies', not the look-ahead points'
    world = env.unwrapped.world
    c = world.bodies
    d = np.linalg.norm(c[:, None] - c[None], axis=2) + 9 * np.eye(len(c))
    assert infos[agents[0]]["min_robot_distance"] == pytest.approx(d.min())
    assert not np.allclose(c, world.positions)


def test_render_draws_the_kept_tree():
    env = MLCCSTShield(parallel_env(num_robots=8, max_steps=5, render_mode="rgb_array"))
    env.reset(seed=0)
    agents = env.unwrapped.possible_agents
    env.step({a: np.zeros(2) for a in agents})
    frame = env.render()
    red = (frame[..., 0] > 180) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
    assert frame.ndim == 3 and red.sum() > 20
