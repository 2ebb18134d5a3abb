"""Gymnasium ids: check_env on every registered id, and the centralised view."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mlccst_env  # noqa: F401 - registers the ids
from mlccst_env.envs.registration import GYM_IDS
from mlccst_env.errors import InputError

IDS = sorted(k for k in gymnasium.registry if k.startswith("mlccst_env/"))


def test_ids_registered():
    assert set(IDS) == set(GYM_IDS) and "mlccst_env/LOSCoordination-v0" in IDS


@pytest.mark.parametrize("env_id", IDS)
def test_check_env(env_id):
    env = gymnasium.make(env_id, max_steps=50)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_centralized_view():
    env = gymnasium.make("mlccst_env/LOSCoordination-v0", max_steps=5, num_robots=8)
    obs, info = env.reset(seed=0)
    n = env.unwrapped.num_robots
    assert obs.shape == env.observation_space.shape == (n * 52,)
    assert env.action_space.shape == (2 * n,)
    assert info["connected"] and len(info["subgroup_lambda2"]) == 4
    par = env.unwrapped.par
    u = np.tile([0.1, 0.0], n).astype(np.float32)
    d0 = par.world.target_distances()
    obs, r, term, trunc, info = env.step(u)
    d1 = par.world.target_distances()
    assert r == pytest.approx(np.mean((d0 - d1) / (0.033 * 0.2)))
    assert not term and not trunc
    for _ in range(4):
        *_, trunc, _ = env.step(u)
    assert trunc
    with pytest.raises(InputError, match="shape"):
        env.unwrapped.step(np.zeros(3))
    with pytest.raises(InputError, match="non-finite"):
        env.unwrapped.step(np.full(2 * n, np.nan))


def test_gym_render():
    pytest.importorskip("matplotlib")
    env = gymnasium.make("mlccst_env/LOSCoordination-v0", render_mode="rgb_array")
    env.reset(seed=1)
    assert env.render().shape == (420, 640, 3)
    env.close()
