"""The native batched TorchRL env (mlccst_env.torchrl): specs, step-for-step equality with the
PettingZoo env it batches, per-copy auto-reset and seeding."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs  # noqa: E402

import mlccst_env  # noqa: E402
from mlccst_env.errors import ConfigError  # noqa: E402
from mlccst_env.torchrl import LOSCoordinationEnv  # noqa: E402
from mlccst_env.wrappers import MLCCSTShield  # noqa: E402


@pytest.mark.parametrize("shield, groups", [(None, "robot"), ("mlccst", "robot"),
                                            ("mlccst", "subgroup")])
def test_specs_are_clean(shield, groups):
    env = LOSCoordinationEnv(num_envs=3, num_robots=8, shield=shield, group_map=groups,
                             max_cycles=15, return_state=True)
    check_env_specs(env, seed=0)
    td = env.rollout(40, break_when_any_done=False)
    assert td.batch_size == torch.Size([3, 40])
    names = ["robot"] if groups == "robot" else [f"subgroup_{g}" for g in range(4)]
    assert sum(td["next", g, "reward"].shape[2] for g in names) == 8
    assert td["next", "state"].shape == (3, 40, 48)
    assert int(td["next", "done"].sum()) == 3 * 2  # every copy truncated at 15 and 30


def step_and_compare(env, td, refs, ref_obs, rng, keys, lengths=None):
    """One batched step of random actions against each copy's PettingZoo reference (refs,
    their last observations ref_obs, updated in place): observations, rewards, the infos
    ``keys`` and the done flags must agree. ``lengths``: the references take each copy's
    episode length at a reset (the batched env draws them, ``episode_lengths``). Returns the
    next root TensorDict."""
    b, n = len(refs), env.num_robots
    a = rng.uniform(-1, 1, (b, n, 2)).astype(np.float32)
    for k in range(b):
        np.testing.assert_array_equal(td["robot", "observation"][k].numpy(),
                                      np.stack([ref_obs[k][x] for x in refs[k].possible_agents]))
    td["robot", "action"] = torch.from_numpy(a)
    out, td = env.step_and_maybe_reset(td)
    for k, ref in enumerate(refs):
        agents = ref.possible_agents
        ref_obs[k], rew, _, trunc, infos = ref.step(dict(zip(agents, a[k], strict=True)))
        np.testing.assert_allclose(out["next", "robot", "reward"][k, :, 0].numpy(),
                                   [rew[x] for x in agents], rtol=1e-6, atol=1e-6)
        for key in keys:
            np.testing.assert_allclose(out["next", "robot", "info", key][k].numpy(),
                                       np.array([infos[x][key] for x in agents],
                                                dtype=np.float32))
        if hasattr(ref, "last_applied"):  # shielded: each robot's applied speed (m/s)
            np.testing.assert_allclose(
                out["next", "robot", "info", "applied_speed"][k].numpy(),
                np.linalg.norm(ref.last_applied, axis=1), rtol=1e-6, atol=1e-7)
        assert bool(out["next", "done"][k]) == trunc[agents[0]]
        if trunc[agents[0]]:  # TorchRL reset this copy; the reference continues its rng
            if lengths is not None:
                lengths[k] = env.copies[k].unwrapped.max_cycles
                ref.unwrapped.max_cycles = lengths[k]
            ref_obs[k] = ref.reset()[0]
    return td


@pytest.mark.parametrize("method, dynamics", [
    ("mlccst", "single_integrator"), ("fixed", "single_integrator"),
    ("mccst", "single_integrator"), ("mlccst", "unicycle"), ("fixed", "unicycle")])
def test_each_copy_is_the_pettingzoo_env_with_its_seed_step_for_step(method, dynamics):
    """The compiled batch step (one filter call for all copies, ``wrappers.batch``, and one
    advance, ``envs.batch``) gives every copy exactly what its own PettingZoo env and shield
    give, infos included, for both bodies."""
    from mlccst_env.shield.report import INFO_KEYS

    b, n, steps = 3, 8, 40
    env = LOSCoordinationEnv(num_envs=b, num_robots=n, max_cycles=25, scripted=False,
                             shield=method, dynamics=dynamics)
    assert env.batch_shield is not None and env.batch_advance is not None
    env.set_seed(7)
    td = env.reset()
    refs = [MLCCSTShield(mlccst_env.parallel_env(num_robots=n, max_cycles=25,
                                                 dynamics=dynamics), method=method)
            for _ in range(b)]
    ref_obs = [r.reset(seed=7 + k)[0] for k, r in enumerate(refs)]
    assert not td["robot", "info", "applied_speed"].any()  # nothing applied at a reset
    rng = np.random.default_rng(0)
    ip = env.batch_shield.setups.arrays["ip"]  # (maps, kernels.fused_filter.IP_FIELDS)
    for step in range(steps):
        # steps 20-29 without the daqp bridge: every copy that needs a QP takes its
        # wrapper's Python path for that step, so both paths are compared
        ip[:, 12] = 0 if 20 <= step < 30 else 1
        td = step_and_compare(env, td, refs, ref_obs, rng,
                              (*INFO_KEYS, "cost", "task_distance", "connected", "lambda2"))
    assert env.batch_shield.slow_calls.get("working-set QP not solved", 0) > 0
    assert env.batch_advance.calls >= steps - 10  # the compiled advance stepped them
    for k, r in enumerate(refs):  # and the copies' own state agrees with the references
        w, rw = env.copies[k].unwrapped.world, r.unwrapped.world
        np.testing.assert_array_equal(w.positions, rw.positions)
        np.testing.assert_array_equal(w.headings, rw.headings)


def test_a_copy_changed_through_copies_is_what_the_next_step_steps():
    """The compiled step keeps the copies' state in arrays; ``env.copies`` hands them out up
    to date, and what a user changes there (here: a robot moved, and the ``fixed`` tree
    forgotten) is what the next steps start from, as in the copy's own PettingZoo env."""
    from mlccst_env.shield.report import INFO_KEYS

    b, n = 2, 8
    env = LOSCoordinationEnv(num_envs=b, num_robots=n, max_cycles=40, scripted=False,
                             shield="fixed")
    env.set_seed(11)
    td = env.reset()
    refs = [MLCCSTShield(mlccst_env.parallel_env(num_robots=n, max_cycles=40), method="fixed")
            for _ in range(b)]
    ref_obs = [r.reset(seed=11 + k)[0] for k, r in enumerate(refs)]
    rng = np.random.default_rng(1)
    keys = (*INFO_KEYS, "cost", "connected")
    for _ in range(6):
        td = step_and_compare(env, td, refs, ref_obs, rng, keys)
    for c in (env.copies[1], refs[1]):
        w = c.unwrapped.world
        far = int(np.argmax(np.linalg.norm(w.positions - w.positions.mean(0), axis=1)))
        w.positions = w.positions.copy()
        w.positions[far] += 0.02 * (w.positions.mean(0) - w.positions[far])
        w._cache = {}
        c.filter._fixed_tree = None
    assert env.copies[1].filter._fixed_tree is None
    for _ in range(6):
        td = step_and_compare(env, td, refs, ref_obs, rng, keys)
    np.testing.assert_array_equal(env.copies[1].unwrapped.world.positions,
                                  refs[1].unwrapped.world.positions)
    np.testing.assert_array_equal(env.copies[1].filter._fixed_tree, refs[1].filter._fixed_tree)


def test_bad_arguments_are_refused():
    with pytest.raises(ConfigError, match="group_map"):
        LOSCoordinationEnv(num_envs=2, group_map="team")
    with pytest.raises(ConfigError, match="num_envs"):
        LOSCoordinationEnv(num_envs=0)
    with pytest.raises(ConfigError, match="shield"):
        LOSCoordinationEnv(num_envs=1, shield="cbf")


@pytest.mark.parametrize("shield, dynamics", [("mlccst", "single_integrator"),
                                              ("fixed", "single_integrator"),
                                              (None, "single_integrator"),
                                              ("mlccst", "unicycle")])
@pytest.mark.parametrize("scenario", ["random", "random:3"])
def test_copies_on_generated_maps_are_their_pettingzoo_envs_step_for_step(scenario, shield,
                                                                           dynamics):
    """A map per episode (``random``): the copies' maps differ, so the compiled step filters
    and advances each copy with its own map's constants, one call each; one fixed generated
    map (``random:3``) takes one call for all. Either way every copy is its PettingZoo env
    with its seed, across the resets that draw new maps (episodes of 5-12 steps: the copies
    reset on different steps, so a reset rebuilds one copy's constants)."""
    from mlccst_env.shield.report import INFO_KEYS

    b, n = 3, 8
    env = LOSCoordinationEnv(num_envs=b, num_robots=n, max_cycles=12, scenario=scenario,
                             shield=shield, episode_lengths=(5, 12), dynamics=dynamics)
    env.set_seed(11)
    td = env.reset()
    refs = [mlccst_env.parallel_env(num_robots=n, max_cycles=12, scenario=scenario,
                                    dynamics=dynamics) for _ in range(b)]
    lengths = [c.unwrapped.max_cycles for c in env.copies]  # drawn per episode and copy
    if shield is not None:
        refs = [MLCCSTShield(r, method=shield) for r in refs]
    for r, m in zip(refs, lengths, strict=True):
        r.unwrapped.max_cycles = m
    ref_obs = [r.reset(seed=11 + k)[0] for k, r in enumerate(refs)]
    adv = env.batch_advance
    assert adv is not None and adv.applies()
    if shield is not None:
        assert env.batch_shield.applies()
        assert env.batch_shield.per_copy == (scenario == "random")
    assert adv.per_copy == (scenario == "random")
    rng = np.random.default_rng(1)
    keys = (*INFO_KEYS, "cost", "task_distance") if shield else ("cost", "task_distance")
    maps: dict = {}  # the scenarios the copies played (kept alive: their ids stay theirs)
    for _ in range(30):
        td = step_and_compare(env, td, refs, ref_obs, rng, keys, lengths)
        maps.update((id(c.unwrapped.scenario), c.unwrapped.scenario) for c in env.copies)
        assert adv.applies() and adv.per_copy == (scenario == "random")
        if shield is not None:
            assert env.batch_shield.applies()
            assert env.batch_shield.per_copy == (scenario == "random")
    assert adv.calls == 30  # every step compiled, across the resets
    assert len(maps) >= (b if scenario == "random:3" else 3 * b)  # >= 3 episodes a copy
    assert len({c.unwrapped.max_cycles for c in env.copies}) > 1  # resets on other steps


def test_a_non_finite_action_names_its_copy_and_robot():
    from mlccst_env.errors import InputError

    env = LOSCoordinationEnv(num_envs=3, num_robots=8, max_cycles=20)
    td = env.reset()
    a = torch.zeros(3, 8, 2)
    a[1, 5, 0] = float("nan")
    td["robot", "action"] = a
    with pytest.raises(InputError, match="copy 1: action has a non-finite entry at robot 5"):
        env.step(td)


_THREADS = """
import torch
torch.set_num_threads(1)
torch.ones(64, 64) @ torch.ones(64, 64)  # torch's OpenMP pool in use before numba's starts
import numba
from mlccst_env.torchrl import LOSCoordinationEnv
env = LOSCoordinationEnv(num_envs=2, num_robots=8, shield="mlccst", max_cycles=10)
env.set_seed(0)
td = env.reset()
for _ in range(3):
    td = env.step_and_maybe_reset(env.rand_action(td))[1]
print(torch.get_num_threads(), numba.get_num_threads())
"""


def test_one_torch_thread_stays_one():
    """Starting numba's OpenMP pool (the compiled step's first call) set the process's
    OpenMP count, torch's, to the core count: ``torch.set_num_threads(1)`` became 2 threads
    of torch and 2 of numba after the first step. A fresh process, so numba's pool starts
    here."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _THREADS], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[-2:] == ["1", "1"]


def test_a_partial_reset_hands_the_other_copies_their_last_step():
    """A reset of some copies (TorchRL's ``_reset`` mask) gives every other copy the
    observation and infos of its last step, without recomputing them."""
    env = LOSCoordinationEnv(num_envs=3, num_robots=8, max_cycles=50)
    env.set_seed(2)
    td = env.reset()
    for _ in range(4):
        td["robot", "action"] = torch.rand(3, 8, 2) * 2 - 1
        out = env.step(td)
        td = out["next"].clone()
    mask = torch.tensor([[True], [False], [False]])
    td["_reset"] = mask
    got = env.reset(td.clone())
    for k in (1, 2):
        torch.testing.assert_close(got["robot", "observation"][k],
                                   out["next", "robot", "observation"][k], rtol=0, atol=0)
        for key in out["next", "robot", "info"].keys():
            torch.testing.assert_close(got["robot", "info", key][k],
                                       out["next", "robot", "info", key][k], rtol=0, atol=0,
                                       equal_nan=True)
    assert not torch.equal(got["robot", "observation"][0], out["next", "robot", "observation"][0])
    assert not got["robot", "info", "applied_speed"][0].any()  # copy 0 was reset
