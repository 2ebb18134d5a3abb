"""Gymnasium ids: check_env on every registered id, the centralised view with and without the
shield, the deprecated v0 ids, and SB3's check_env with no warning."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mlccst_env
from mlccst_env.envs.registration import GYM_IDS
from mlccst_env.errors import ConfigError, InputError
from mlccst_env.shield.report import NO_STATUS, STATUS_CODES, TEAM_INFO_KEYS

IDS = sorted(k for k in gymnasium.registry if k.startswith("mlccst_env/"))
CURRENT = [k for k in IDS if k.endswith("-v2")]


def test_ids_registered():
    assert set(IDS) == set(GYM_IDS)
    assert {"mlccst_env/LOSCoordination-v2", "mlccst_env/LOSCoordinationUnicycle-v2",
            "mlccst_env/LOSCoordination-v0"} <= set(IDS)


@pytest.mark.parametrize("env_id", CURRENT)
@pytest.mark.parametrize("shield", [None, "mlccst"])
def test_check_env(env_id, shield):
    env = gymnasium.make(env_id, max_cycles=50, num_robots=8, shield=shield)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_v1_ids_warn_and_build_v1s_task():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gymnasium.make("mlccst_env/LOSCoordination-v1", max_cycles=5, num_robots=8)
    assert any(w.category is DeprecationWarning and "-v1 Gymnasium ids are deprecated"
               in str(w.message) for w in caught)
    par = env.unwrapped.par
    assert (par.slots, par.reward_kind, par.action_scale) == ("even", "slot", "unit")


def test_v0_ids_warn_and_take_velocities():
    with warnings.catch_warnings(record=True) as caught:  # ours, and Gymnasium's "out of date"
        warnings.simplefilter("always")
        env = gymnasium.make("mlccst_env/LOSCoordination-v0", max_cycles=5, num_robots=8)
    assert any(w.category is DeprecationWarning and "-v0 Gymnasium ids are deprecated"
               in str(w.message) for w in caught)
    assert env.unwrapped.par.action_scale == "velocity"
    assert env.action_space.high.max() == pytest.approx(0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped, skip_render_check=True)


def test_centralized_view():
    env = gymnasium.make("mlccst_env/LOSCoordination-v2", max_cycles=5, num_robots=8)
    obs, info = env.reset(seed=0)
    n = env.unwrapped.num_robots
    assert obs.shape == env.observation_space.shape == (n * 52,)
    assert env.action_space.shape == (2 * n,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert info["connected"] and len(info["subgroup_lambda2"]) == 4
    assert not any(k.startswith("shield_") for k in info)  # no shield: no shield figures
    par = env.unwrapped.par
    u = np.tile([0.5, 0.0], n).astype(np.float32)  # half the speed limit, 0.1 m/s
    d0 = par.world.task_distances()
    x0 = par.world.positions.copy()
    obs, r, term, trunc, info = env.step(u)
    np.testing.assert_allclose(par.world.positions - x0, np.tile([0.033 * 0.1, 0.0], (n, 1)),
                               atol=1e-12)
    d1 = par.world.task_distances()
    assert r == pytest.approx(np.mean((d0 - d1) / (0.033 * 0.2)))
    assert not term and not trunc
    for _ in range(4):
        *_, trunc, _ = env.step(u)
    assert trunc
    with pytest.raises(InputError, match="episode is over"):
        env.unwrapped.step(u)
    env.reset(seed=0)
    with pytest.raises(InputError, match="shape"):
        env.unwrapped.step(np.zeros(3))
    with pytest.raises(InputError, match="non-finite"):
        env.unwrapped.step(np.full(2 * n, np.nan))


def test_shielded_view_matches_the_shielded_parallel_env():
    """Same start (same seed, Gymnasium's generator vs the env's: same draws), same filter,
    same dynamics and speed limit: the same trajectory and the team's shield figures."""
    from mlccst_env.wrappers import MLCCSTShield

    env = gymnasium.make("mlccst_env/LOSCoordination-v2", max_cycles=30, num_robots=8,
                         shield="mlccst", shield_params={"gamma": 5.0}, correction_penalty=1.0)
    obs, info = env.reset(seed=3)
    assert set(TEAM_INFO_KEYS) <= set(info) and info["shield_status"] == NO_STATUS
    shield = env.unwrapped.shield
    assert shield.method == "mlccst" and shield.params.gamma == 5.0
    par = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=30), gamma=5.0,
                       correction_penalty=1.0)
    pobs, _ = par.reset(seed=3)
    np.testing.assert_array_equal(obs, np.concatenate([pobs[a] for a in par.possible_agents]))
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1.5, 1.5, 16).astype(np.float32)  # beyond the box: clipped alike
        obs, r, _, trunc, info = env.step(a)
        pobs, prew, _, _, pinfo = par.step({g: a[2 * i:2 * i + 2]
                                            for i, g in enumerate(par.possible_agents)})
        np.testing.assert_array_equal(env.unwrapped.world.positions, par.unwrapped.world.positions)
        assert np.linalg.norm(shield.last_applied, axis=1).max() <= 0.2 * (1 + 1e-12)
        assert r == pytest.approx(np.mean(list(prew.values())))
        rep = shield.last_report
        assert info["shield_status"] == STATUS_CODES[rep.status] == pinfo["robot_0"][
            "shield_status"]
        assert info["shield_deviation"] == pytest.approx(rep.deviation)
        assert set(TEAM_INFO_KEYS) <= set(info)
    assert trunc and shield.stats.steps == 30 and shield.stats.collisions == 0
    with pytest.raises(ConfigError, match="unknown method 'magic'"):
        gymnasium.make("mlccst_env/LOSCoordination-v2", shield="magic")
    with pytest.raises(ConfigError, match="need shield"):
        gymnasium.make("mlccst_env/LOSCoordination-v2", shield_params={"gamma": 5.0})


@pytest.mark.parametrize("shield", [None, "mlccst"])
def test_sb3_check_env_gives_no_warning(shield):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make("mlccst_env/LOSCoordination-v2", max_cycles=20, num_robots=8,
                         shield=shield)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped, warn=True, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_gym_render():
    pytest.importorskip("matplotlib")
    env = gymnasium.make("mlccst_env/LOSCoordination-v2", render_mode="rgb_array")
    env.reset(seed=1)
    assert env.render().shape == (420, 640, 3)
    env.close()
