"""The copies' nominal controllers on arrays (``envs.batch_nominal.BatchNominal``, kernel
``kernels.nominal.nominal_batch``) against their oracle, each copy's own policy and env in
Python. ``tests/test_env_step_kernel.py`` runs the env options through it; here every escape
mode and short stall windows (many escapes per episode), and the kernel's numpy sum."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from mlccst_env.agents import EscapePolicy  # noqa: E402
from mlccst_env.envs.batch import BatchAdvance  # noqa: E402
from mlccst_env.envs.batch_nominal import BatchNominal  # noqa: E402
from mlccst_env.torchrl import LOSCoordinationEnv  # noqa: E402


def test_np_sum_is_numpys_sum_bit_for_bit():
    from numba import njit

    from mlccst_env.kernels import nominal

    np_sum = njit(lambda a: nominal.np_sum(a))  # the helper has no Python entry of its own
    rng = np.random.default_rng(0)
    for n in [*range(0, 140), 255, 256, 257, 300, 1000, 1031]:
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-4, 4, n)
        assert np_sum(a) == np.sum(a), n
        assert np_sum(a) / max(n, 1) == (a.mean() if n else 0.0), n


def _leaves(td) -> dict:
    return {k: v for k, v in td.items(include_nested=True, leaves_only=True)}


def _with_policies(env, **params) -> None:
    """Give every copy of the batched ``env`` an escape controller with ``params`` and
    rebuild its compiled advance (which reads them)."""
    for c in env._copies:
        base = c.unwrapped
        base._scripted_policy = EscapePolicy(base.scenario, base.obs_layout,
                                             action_scale=base.action_scale, **params)
    if env.batch_advance is not None:
        env.batch_advance = BatchAdvance.build([c.unwrapped for c in env._copies],
                                               lambda2=True)


@pytest.mark.parametrize("trigger, action_mode", [(False, "command"), (True, "command"),
                                                  (True, "subgoal")])
def test_every_escape_mode_matches_each_copys_python_controller(trigger, action_mode):
    params = dict(window=12, duration=14, trigger_window=6,
                  mode=("follow", "hub_follow", "team", "hub", "scatter"))
    kw = dict(shield="mlccst", scripted=True, nominal="escape", progress_clock=True,
              hold_in_region=True, escape_trigger=trigger, max_cycles=400,
              action_mode=action_mode, hold_escape=action_mode == "subgoal")
    if action_mode == "subgoal":
        kw["scripted"] = False  # sub-goals are not a residual on the scripted command
        kw["info_level"] = "basic"  # no lambda_2 cache: the controllers find their own graphs
    b, n = 3, 8
    envs = [LOSCoordinationEnv(num_envs=b, num_robots=n, **kw) for _ in range(2)]
    fast, slow = envs
    tds = []
    for e in envs:
        e.set_seed(11)
        tds.append(e.reset())
    for e in envs:
        _with_policies(e, **params)
        e._reload()  # the new policies' fresh state into the arrays
    slow.batch_advance = None
    assert fast.batch_advance is not None and fast.batch_advance.nominal is not None
    rng = np.random.default_rng(2)
    dim = fast.action_spec["robot", "action"].shape[-1]
    for step in range(300 if action_mode == "subgoal" else 160):  # sub-goals stall later
        a = rng.uniform(-1, 1, (b, n, dim)) * 0.2  # small corrections: the team stalls
        if trigger:
            a[..., 2] = rng.choice([-1.0, 1.0], (b, 1))
        outs = []
        for k, e in enumerate(envs):
            tds[k]["robot", "action"] = torch.from_numpy(a.astype(np.float32))
            out, tds[k] = e.step_and_maybe_reset(tds[k])
            outs.append(out)
        got, want = _leaves(outs[0]["next"]), _leaves(outs[1]["next"])
        for key, v in want.items():
            np.testing.assert_array_equal(got[key].numpy(), v.numpy(),
                                          err_msg=f"{key} at step {step}")
    pols = [(c.unwrapped._scripted_policy, s.unwrapped._scripted_policy)
            for c, s in zip(fast.copies, slow.copies, strict=True)]
    for pf, ps in pols:
        assert pf.escapes == ps.escapes and pf._left == ps._left
        assert pf.requested_escapes == ps.requested_escapes
        assert list(pf._history) == list(ps._history)
        np.testing.assert_array_equal(pf._slots, ps._slots)
    if action_mode == "command":
        assert min(pf.escapes for pf, _ in pols) >= len(params["mode"])  # every mode ran
    else:  # escapes (some started by the votes) under the escape's hold
        assert sum(pf.escapes for pf, _ in pols) >= 3
    if trigger:
        assert sum(pf.requested_escapes for pf, _ in pols) > 0


def test_a_users_own_controller_keeps_the_python_path():
    import mlccst_env

    uni = mlccst_env.parallel_env(num_robots=8, nominal="escape", progress_clock=True,
                                  dynamics="unicycle").unwrapped
    sub = mlccst_env.parallel_env(num_robots=8, nominal="escape", progress_clock=True,
                                  action_mode="subgoal").unwrapped
    ok = mlccst_env.parallel_env(num_robots=8, nominal="escape", progress_clock=True).unwrapped
    assert BatchNominal.supports(uni) and BatchNominal.supports(sub)
    assert BatchNominal.supports(ok)

    class Mine(EscapePolicy):  # a user's controller: its own plan, not the kernel's
        pass

    ok._scripted_policy = Mine(ok.scenario, ok.obs_layout)
    assert not BatchNominal.supports(ok)
    assert BatchAdvance.build([ok, sub]) is None or BatchAdvance.build([ok]).nominal is None
