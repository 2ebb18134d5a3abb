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
from mlccst_env.world.dynamics import Unicycle  # noqa: E402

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
    # unicycle bodies: the kernel steps the look-ahead points and headings, the filter
    # works on the bodies (a collision-prone raw run checks the bodies' collision cost)
    "unicycle": dict(shield="mlccst", dynamics="unicycle", held_edges=2, correction=True),
    "unicycle-fixed-residual": dict(shield="fixed", dynamics="unicycle", scripted=True,
                                    in_region=True),
    "unicycle-raw": dict(shield=None, dynamics="unicycle", scripted=True),
    "unicycle-escape-subgoal": dict(shield="mlccst", dynamics="unicycle", nominal="escape",
                                    action_mode="subgoal", progress_clock=True,
                                    hold_in_region=True, episode_lengths=(70, 90)),
    # issue 32's training env: the escape controller's block and the progress clock are
    # filled per copy after the kernel (stalls start from step 60: the episodes run to 90)
    "escape-residual": dict(shield="mlccst", scripted=True, nominal="escape", held_edges=3,
                            correction=True, time_left=True, in_region=True,
                            progress_clock=True, hold_in_region=True, hold_fade=0.1,
                            region_reward=0.05, success_reward=0.5, progress_reward=0.0,
                            episode_lengths=(70, 90)),
    # the actions are mapped per copy by the batched env (sub-goals; the hold without a
    # shield), the advance is the kernel's
    "escape-subgoal": dict(shield="mlccst", nominal="escape", action_mode="subgoal",
                           progress_clock=True, hold_in_region=True, episode_lengths=(70, 90)),
    "raw-hold": dict(shield=None, scripted=True, hold_in_region=True, hold_fade=0.1),
    # the votes of the escape trigger (a third action entry) reach each copy's controller
    # (random commands stall the team within the 20 steps a vote needs)
    "escape-trigger": dict(shield="mlccst", scripted=True, nominal="escape",
                           escape_trigger=True, progress_clock=True, episode_lengths=(70, 90)),
    # the escape holds every correction while it runs (hold_escape)
    "escape-hold-escape": dict(shield="mlccst", scripted=True, nominal="escape",
                               progress_clock=True, hold_escape=True,
                               episode_lengths=(70, 90)),
    # the plain controller's hold and the progress clock, no scripted block
    "task-clock-hold": dict(shield="mlccst", progress_clock=True, hold_in_region=True,
                            hold_fade=0.05, episode_lengths=(9, 21)),
    # the progress clock alone (no controller: the plain one's clock on the arrays)
    "clock-only": dict(shield="mlccst", progress_clock=True, episode_lengths=(9, 21)),
    # unicycles under the escape controller: the plan of the points, the LOS graph of the bodies
    "unicycle-escape-residual": dict(shield="mlccst", dynamics="unicycle", scripted=True,
                                     nominal="escape", progress_clock=True, hold_in_region=True,
                                     hold_fade=0.1, episode_lengths=(70, 90)),
    # sub-goal actions with the votes and the escape's hold
    "escape-subgoal-trigger": dict(shield="mlccst", nominal="escape", action_mode="subgoal",
                                   escape_trigger=True, hold_escape=True, hold_in_region=True,
                                   progress_clock=True, episode_lengths=(70, 90)),
    # a new generated map per episode under the escape controller (the roadmaps' sizes vary)
    "escape-random-maps": dict(shield="mlccst", scenario="random", scripted=True,
                               nominal="escape", progress_clock=True, hold_in_region=True,
                               episode_lengths=(70, 90)),
}
STEPS = {"escape-residual": 200, "escape-subgoal": 100, "escape-trigger": 200,
         "unicycle-escape-subgoal": 100, "escape-hold-escape": 200, "escape-random-maps": 200,
         "unicycle-escape-residual": 200, "escape-subgoal-trigger": 200}
#: the cases whose nominal controllers run on arrays (envs.batch_nominal; the others' either
#: need none or keep each copy's Python controller: unicycles, sub-goal actions)
ON_ARRAYS = {"escape-residual", "raw-hold", "escape-trigger", "escape-hold-escape",
             "task-clock-hold", "escape-random-maps", "escape-subgoal",
             "unicycle-escape-subgoal", "unicycle-escape-residual", "escape-subgoal-trigger",
             "clock-only"}


def _leaves(td) -> dict:
    return {k: v for k, v in td.items(include_nested=True, leaves_only=True)}


def _same_copies(fast: list, slow: list) -> None:
    """Each copy's env and wrapper state, as the kernel's arrays left them (synced when
    taken), against the copies stepped in Python: positions, step, last observation, the
    tree the env shows, and the shield's running figures."""
    for c_fast, c_slow in zip(fast, slow, strict=True):
        f, s = c_fast.unwrapped, c_slow.unwrapped
        np.testing.assert_array_equal(f.world.positions, s.world.positions)
        np.testing.assert_array_equal(f.world.headings, s.world.headings)
        assert f.world.steps == s.world.steps and f.agents == s.agents
        np.testing.assert_array_equal(f._obs, s._obs)
        if hasattr(c_slow, "stats"):
            np.testing.assert_array_equal(f.enforced_edges, s.enforced_edges)
            np.testing.assert_array_equal(c_fast.last_applied, c_slow.last_applied)
            keep = ("steps", "intervened", "backtracks", "collisions", "disconnections",
                    "status_counts")
            assert ({k: v for k, v in c_fast.stats.as_dict().items() if k in keep}
                    == {k: v for k, v in c_slow.stats.as_dict().items() if k in keep})
            assert c_fast.filter.calls == c_slow.filter.calls
            np.testing.assert_array_equal(c_fast.filter._fixed_tree, c_slow.filter._fixed_tree)


@pytest.mark.parametrize("case", list(CASES))
def test_the_compiled_advance_is_each_copys_python_step_bit_for_bit(case):
    kw = dict(CASES[case])
    b, n = 4, 8
    envs = [LOSCoordinationEnv(num_envs=b, num_robots=n, max_cycles=17, return_state=True,
                               **kw) for _ in range(2)]
    fast, slow = envs
    assert fast.batch_advance is not None
    assert (fast.batch_advance.nominal is not None) == (case in ON_ARRAYS)
    slow.batch_advance = None  # the oracle: every copy's env.advance in Python
    tds = []
    for e in envs:
        e.set_seed(5)
        tds.append(e.reset())
    np.testing.assert_array_equal(tds[0]["robot", "observation"], tds[1]["robot", "observation"])
    rng = np.random.default_rng(3)
    steps, escaped = STEPS.get(case, 40), False
    dim = fast.action_spec["robot", "action"].shape[-1]
    for step in range(steps):
        a = torch.from_numpy(rng.uniform(-1, 1, (b, n, dim)).astype(np.float32))
        outs = []
        for k, e in enumerate(envs):
            tds[k]["robot", "action"] = a.clone()
            out, tds[k] = e.step_and_maybe_reset(tds[k])
            outs.append(out)
        got, want = _leaves(outs[0]["next"]), _leaves(outs[1]["next"])
        if kw.get("progress_clock"):  # some copy's nominal controller escaped a stall
            clock = fast.copies[0].unwrapped.obs_layout.slice("progress_clock")
            escaped = escaped or bool((got["robot", "observation"][..., clock][..., 1]
                                       > 0).any())
        assert got.keys() == want.keys()
        for key, v in want.items():
            np.testing.assert_array_equal(got[key].numpy(), v.numpy(), err_msg=str(key))
        if step % 7 == 6:  # the copies are synced when taken: several steps at once here
            _same_copies(fast.copies, slow.copies)
    _same_copies(fast.copies, slow.copies)
    assert fast.batch_advance.calls == steps
    if case in ("escape-residual", "escape-trigger", "escape-hold-escape",
                "escape-random-maps", "unicycle-escape-residual"):  # the escape ran
        assert escaped
    if case == "escape-trigger":  # and some escape was one the votes asked for
        assert sum(c.unwrapped._scripted_policy.requested_escapes for c in fast.copies) > 0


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

    own = mlccst_env.parallel_env(num_robots=8, own_neighbours=2).unwrapped
    assert not BatchAdvance.supports(own)
    team = mlccst_env.parallel_env(num_robots=8, team_reward=0.5,
                                   team_reward_scope="team").unwrapped
    assert not BatchAdvance.supports(team)
    # the escape controller's block and the progress clock: filled per copy after the kernel
    esc = mlccst_env.parallel_env(num_robots=8, scripted=True, nominal="escape",
                                  progress_clock=True).unwrapped
    assert BatchAdvance.supports(esc)
    assert BatchAdvance.supports(mlccst_env.parallel_env(num_robots=8, scripted=True).unwrapped)
    # copies of other bodies (or other unicycle models) are not stepped in one call
    si = mlccst_env.parallel_env(num_robots=8).unwrapped
    uni = mlccst_env.parallel_env(num_robots=8, dynamics="unicycle").unwrapped
    assert BatchAdvance.supports(uni) and BatchAdvance.build([si, uni]) is None
    other = mlccst_env.parallel_env(num_robots=8, dynamics="unicycle").unwrapped
    other.reset(seed=0)
    other.world.dynamics = Unicycle(projection_distance=0.08)
    assert BatchAdvance.build([uni, other]) is None

    class Drift(Unicycle):  # another model of the same kind: not what the kernel steps
        def step(self, positions, headings, u, dt):
            return positions + dt * u + 0.001, headings

    other.world.dynamics = Drift()
    assert not BatchAdvance.supports(other)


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
