"""The compiled advance of B copies (``envs.batch.BatchAdvance``, kernel
``kernels.env_step.env_batch``) against its oracle, each copy's own PettingZoo env stepped in
Python: the batched TorchRL env with the advance and with it switched off must agree bit for
bit (observations, rewards, dones, every info, the state), over resets, on the shielded path
(both the kernel's copies and those the filter sends to Python) and unshielded."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from mlccst_env.envs.batch import BatchAdvance  # noqa: E402
from mlccst_env.torchrl import LOSCoordinationEnv  # noqa: E402

CASES = {
    "mlccst": dict(shield="mlccst"),
    "mlccst-held-correction-penalties": dict(
        shield="mlccst", held_edges=3, correction=True, team_reward=0.5,
        disconnect_penalty=0.2, region_reward=0.05, success_reward=0.5, progress_reward=0.3,
        shield_params={"correction_penalty": 0.3, "intervention_penalty": 0.1}),
    "fixed": dict(shield="fixed"),
    "residual-blocks": dict(shield="mlccst", scripted=True, time_left=True, in_region=True,
                            episode_lengths=(9, 21)),
    "raw": dict(shield=None, held_edges=2, scripted=True),
}


def _leaves(td) -> dict:
    return {k: v for k, v in td.items(include_nested=True, leaves_only=True)}


@pytest.mark.parametrize("case", list(CASES))
def test_the_compiled_advance_is_each_copys_python_step_bit_for_bit(case):
    kw = dict(CASES[case])
    b, n = 4, 8
    envs = [LOSCoordinationEnv(num_envs=b, num_robots=n, max_cycles=17, return_state=True,
                               **kw) for _ in range(2)]
    fast, slow = envs
    assert fast.batch_advance is not None
    slow.batch_advance = None  # the oracle: every copy's env.advance in Python
    tds = []
    for e in envs:
        e.set_seed(5)
        tds.append(e.reset())
    np.testing.assert_array_equal(tds[0]["robot", "observation"], tds[1]["robot", "observation"])
    rng = np.random.default_rng(3)
    for _ in range(40):
        a = torch.from_numpy(rng.uniform(-1, 1, (b, n, 2)).astype(np.float32))
        outs = []
        for k, e in enumerate(envs):
            tds[k]["robot", "action"] = a.clone()
            out, tds[k] = e.step_and_maybe_reset(tds[k])
            outs.append(out)
        got, want = _leaves(outs[0]["next"]), _leaves(outs[1]["next"])
        assert got.keys() == want.keys()
        for key, v in want.items():
            np.testing.assert_array_equal(got[key].numpy(), v.numpy(), err_msg=str(key))
        for c_fast, c_slow in zip(fast.copies, slow.copies, strict=True):
            np.testing.assert_array_equal(c_fast.unwrapped.world.positions,
                                          c_slow.unwrapped.world.positions)
    assert fast.batch_advance.calls == 40


def test_the_returned_tensors_do_not_share_the_kernels_buffers():
    env = LOSCoordinationEnv(num_envs=2, num_robots=8, max_cycles=30)
    td = env.reset()
    td["robot", "action"] = torch.full((2, 8, 2), 0.5)
    first = env.step(td)["next", "robot", "observation"].clone()
    out = env.step(td)
    td2 = out["next"]
    kept = td2["robot", "observation"].clone()
    env.step(td)
    np.testing.assert_array_equal(td2["robot", "observation"], kept)
    assert not torch.equal(first, kept)


def test_the_advance_declines_what_it_does_not_reproduce():
    import mlccst_env

    uni = mlccst_env.parallel_env(num_robots=8, dynamics="unicycle").unwrapped
    assert not BatchAdvance.supports(uni)
    esc = mlccst_env.parallel_env(num_robots=8, scripted=True, nominal="escape").unwrapped
    assert not BatchAdvance.supports(esc)  # the escape controller keeps state: Python
    clock = mlccst_env.parallel_env(num_robots=8, progress_clock=True).unwrapped
    assert not BatchAdvance.supports(clock)
    assert BatchAdvance.supports(mlccst_env.parallel_env(num_robots=8, scripted=True).unwrapped)
    sub = mlccst_env.parallel_env(num_robots=8, action_mode="subgoal").unwrapped
    assert not BatchAdvance.supports(sub)
    env = LOSCoordinationEnv(num_envs=2, num_robots=8, dynamics="unicycle")
    assert env.batch_advance is None


def test_info_level_basic_skips_lambda2_and_changes_nothing_else():
    b, n = 3, 8
    full = LOSCoordinationEnv(num_envs=b, num_robots=n, max_cycles=12)
    basic = LOSCoordinationEnv(num_envs=b, num_robots=n, max_cycles=12, info_level="basic")
    tds = []
    for e in (full, basic):
        e.set_seed(2)
        tds.append(e.reset())
    rng = np.random.default_rng(4)
    for _ in range(15):
        a = torch.from_numpy(rng.uniform(-1, 1, (b, n, 2)).astype(np.float32))
        outs = []
        for k, e in enumerate((full, basic)):
            tds[k]["robot", "action"] = a.clone()
            out, tds[k] = e.step_and_maybe_reset(tds[k])
            outs.append(_leaves(out["next"]))
        for key, v in outs[0].items():
            if key[-1] in ("lambda2", "subgroup_lambda2"):
                assert torch.isnan(outs[1][key]).all()
                assert (v > 0).any() or not outs[0][("robot", "info", "connected")].any()
            else:
                np.testing.assert_array_equal(outs[1][key].numpy(), v.numpy(), err_msg=str(key))


def test_a_bad_info_level_is_refused():
    from mlccst_env.errors import ConfigError

    with pytest.raises(ConfigError, match="info_level"):
        LOSCoordinationEnv(num_envs=1, info_level="all")
