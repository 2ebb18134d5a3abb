"""The learned escape trigger (issue 32): ``EscapePolicy.request`` and the env's
``escape_trigger`` option (a third action entry, the robot's vote to start the escape now),
through every face: the PettingZoo env, the centralised view, the shield, the batched TorchRL
env and a torchrl training run with its export."""

from __future__ import annotations

import json

import numpy as np
import pytest

import mlccst_env
from mlccst_env.agents import EscapePolicy
from mlccst_env.errors import ConfigError, InputError
from mlccst_env.wrappers import MLCCSTShield

OPTIONS = dict(num_robots=8, nominal="escape", action_mode="subgoal", max_cycles=1500)


def _shielded(**kw):
    return MLCCSTShield(mlccst_env.parallel_env(**{**OPTIONS, **kw}))


def _first_escape(policy, env, request: bool, steps: int = 1500) -> int | None:
    """Drive ``env`` (the plain escape env, sub-goal 0) while ``policy`` plans on the same
    states, asking it for an escape every step when ``request``: the step its first escape
    starts."""
    base = env.unwrapped
    for t in range(steps):
        if request:
            policy.request()
        policy.plan(base.world)
        if policy.escaping:
            return t
        env.step(dict.fromkeys(base.possible_agents, np.zeros(2)))
    return None


def test_a_request_starts_the_escape_after_the_shorter_stall_and_not_before():
    """Asked every step, the controller escapes exactly where a 20-step window would; never
    asked, where its own 60-step window does; a request while the team moves does nothing."""
    starts = {}
    for name, policy, request in (("asked", EscapePolicy, True), ("own", EscapePolicy, False),
                                  ("w20", lambda sc: EscapePolicy(sc, window=20), False)):
        env = _shielded()
        env.reset(seed=1000)
        pol = policy(env.unwrapped.scenario)
        starts[name] = _first_escape(pol, env, request)
        if name == "asked":
            assert pol.requested_escapes == pol.escapes == 1
        else:
            assert pol.requested_escapes == 0
    assert starts["asked"] == starts["w20"] is not None
    assert starts["own"] is not None and starts["own"] >= starts["asked"] + 40
    env = _shielded()
    env.reset(seed=1000)
    pol = EscapePolicy(env.unwrapped.scenario)
    for _ in range(30):  # the team is still closing in: no stall of 20 steps yet
        pol.request()
        pol.plan(env.unwrapped.world)
        assert not pol.escaping
        env.step(dict.fromkeys(env.unwrapped.possible_agents, np.zeros(2)))
    with pytest.raises(ConfigError, match="trigger_window"):
        EscapePolicy(env.unwrapped.scenario, window=30, trigger_window=31)


def test_votes_against_are_the_env_without_the_trigger_bit_for_bit():
    with_votes, without = _shielded(escape_trigger=True), _shielded()
    for e in (with_votes, without):
        e.reset(seed=1000)
    rng = np.random.default_rng(4)
    agents = with_votes.unwrapped.possible_agents
    for _ in range(600):  # the controller's own escape starts at step 432
        a = rng.uniform(-1, 1, (8, 2))
        votes = np.concatenate([a, np.full((8, 1), -1.0)], axis=1)
        o1, r1, *_ = with_votes.step(dict(zip(agents, votes, strict=True)))
        o2, r2, *_ = without.step(dict(zip(agents, a, strict=True)))
        assert all(np.array_equal(o1[k], o2[k]) for k in agents)
        assert r1 == r2
    assert with_votes.unwrapped._scripted_policy.escapes >= 1
    assert with_votes.unwrapped._scripted_policy.requested_escapes == 0
    np.testing.assert_array_equal(with_votes.unwrapped.world.positions,
                                  without.unwrapped.world.positions)


def test_the_team_asks_when_its_mean_clipped_vote_is_above_zero():
    env = mlccst_env.parallel_env(**OPTIONS, escape_trigger=True)
    env.reset(seed=0)
    pol = env._scripted_policy
    cases = {(1.0,) * 5 + (-0.5,) * 3: True,   # mean 0.4375
             (1.0,) * 3 + (-1.0,) * 5: False,  # mean -0.25
             (9.0,) + (-1.0,) * 7: False,      # clipped to 1 first: mean -0.75
             (0.0,) * 8: False}                # not above 0
    for votes, asks in cases.items():
        pol._requested = False
        a = np.concatenate([np.zeros((8, 2)), np.array(votes)[:, None]], axis=1)
        env.action_array_to_velocity(a)
        assert pol._requested is asks, votes


def test_the_trigger_is_a_third_action_entry_with_clear_errors():
    env = mlccst_env.parallel_env(**OPTIONS, escape_trigger=True)
    assert env.action_space("robot_0").shape == (3,) and env.action_dim == 3
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"shape \(3,\), got \(2,\)"):
        env.step(dict.fromkeys(env.possible_agents, np.zeros(2)))
    act = env.velocity_to_action(np.zeros((8, 2)))  # a command that asks for nothing
    assert all(v.shape == (3,) and v[2] == -1.0 for v in act.values())
    env.step(act)
    with pytest.raises(ConfigError, match="nominal='escape'"):
        mlccst_env.parallel_env(escape_trigger=True)
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    with pytest.raises(ConfigError, match="directly over it"):
        MLCCSTShield(BaseParallelWrapper(mlccst_env.parallel_env(**OPTIONS)))


def test_the_centralised_view_takes_three_entries_per_robot():
    from mlccst_env.envs.centralized import CentralizedLOSEnv

    env = CentralizedLOSEnv(**OPTIONS, escape_trigger=True, shield="mlccst")
    assert env.action_space.shape == (24,)
    env.reset(seed=1000)
    for _ in range(3):
        env.step(np.tile([0.0, 0.0, 1.0], 8))
    with pytest.raises(InputError, match=r"\(24,\) or \(8, 3\)"):
        env.step(np.zeros(16))
    # without a shield the sub-goal actions are sub-goals too (the nominal command at 0)
    raw = CentralizedLOSEnv(**OPTIONS, escape_trigger=True)
    raw.reset(seed=1000)
    twin = EscapePolicy(raw.scenario)
    twin_start = raw.world.positions.copy()
    u = twin.team_action(raw.world)
    raw.step(np.tile([0.0, 0.0, -1.0], 8))
    ref = CentralizedLOSEnv(num_robots=8, max_cycles=1500)  # plain velocity actions
    ref.reset(seed=1000)
    np.testing.assert_array_equal(ref.world.positions, twin_start)
    ref.step(u.ravel() / ref.par.limits.u_max)  # (u / u_max) u_max: u up to one rounding
    np.testing.assert_allclose(raw.world.positions, ref.world.positions, rtol=0, atol=1e-15)


def test_compose_and_the_residual_mean_leave_the_vote_to_the_network():
    import torch

    from mlccst_env.training.residual import compose
    from mlccst_env.training.torchrl_modules import _modules_classes

    res = np.array([[0.25, -0.5, 0.75], [0.75, 0.75, -2.0]], dtype=np.float32)
    cmd = np.array([[0.5, 0.5], [0.5, -0.5]], dtype=np.float32)
    want = np.array([[0.75, 0.0, 0.75], [1.0, 0.25, -1.0]], dtype=np.float32)
    got = compose(res, cmd)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(compose(res[:, :2], cmd), want[:, :2])
    mean_cls, _, _ = _modules_classes()
    obs = torch.tensor([[3.0, 0.5, -0.5]])
    mean = mean_cls(lambda o: torch.tensor([[0.25, 0.25, 0.75]]), residual=True)
    torch.testing.assert_close(mean(obs), torch.tensor([[0.75, -0.25, 0.75]]))


def test_the_batched_env_passes_each_copys_votes_to_its_controller():
    import torch

    from mlccst_env.torchrl import LOSCoordinationEnv

    env = LOSCoordinationEnv(num_envs=2, escape_trigger=True, progress_clock=True,
                             **{**OPTIONS, "max_cycles": 600})
    assert env.action_spec["robot", "action"].shape == (2, 8, 3)
    env.set_seed(1000)
    td = env.reset()
    votes = torch.zeros(2, 8, 3)
    votes[0, :, 2], votes[1, :, 2] = 1.0, -1.0  # copy 0 asks every step, copy 1 never
    for _ in range(599):  # the first stalls come after step 400 (one episode, no reset)
        td["robot", "action"] = votes
        _, td = env.step_and_maybe_reset(td)
    asked = [c.unwrapped._scripted_policy.requested_escapes for c in env.copies]
    assert asked[0] >= 1 and asked[1] == 0


@pytest.mark.usefixtures("one_torch_thread")
def test_a_trigger_run_trains_exports_three_entries_and_evaluates(tmp_path):
    from mlccst_env.cli import main as mlccst_main
    from mlccst_env.training import TrainConfig, load_trained

    out = tmp_path / "trig"
    cli = ["train", "--backend", "torchrl", "--num-robots", "4", "--max-cycles", "30",
           "--n-envs", "2", "--n-steps", "16", "--batch-size", "32", "--n-epochs", "1",
           "--timesteps", "256", "--seed", "3", "--nominal", "escape", "--action-mode",
           "subgoal", "--escape-trigger", "--trigger-init", "-0.5",
           "--trigger-log-std-init", "-0.7", "--observe-progress", "--no-progress",
           "--out", str(out)]
    assert mlccst_main(cli) == 0
    spec = json.loads((out / "policy.json").read_text())
    assert spec["action_dim"] == 3
    cfg = TrainConfig.from_dict(json.loads((out / "train_summary.json").read_text())["config"])
    assert cfg.escape_trigger and cfg.env_options()["escape_trigger"] is True
    assert (cfg.trigger_init, cfg.trigger_log_std_init) == (-0.5, -0.7)
    pol, env = load_trained(out)
    assert env.unwrapped.escape_trigger
    obs, _ = env.reset(seed=0)
    act, _ = pol.predict(obs)
    assert all(a.shape == (3,) for a in act.values())
    env.step(act)
    ev = tmp_path / "eval"
    assert mlccst_main(["eval", str(out), "--seeds", "1000", "--horizons", "20",
                        "--baselines", "escape", "--no-animation", "--no-progress",
                        "--out", str(ev)]) == 0
    with pytest.raises(ConfigError, match="nominal escape"):
        TrainConfig(backend="torchrl", action_mode="subgoal", escape_trigger=True)
    with pytest.raises(ConfigError, match="torchrl"):
        TrainConfig(nominal="escape", action_mode="subgoal", escape_trigger=True)


def test_the_votes_start_where_trigger_init_says():
    import torch

    from mlccst_env.training import TrainConfig
    from mlccst_env.training.torchrl_modules import build_modules

    cfg = TrainConfig(backend="torchrl", nominal="escape", action_mode="subgoal",
                      escape_trigger=True, trigger_init=-0.5, trigger_log_std_init=-0.7,
                      log_std_init=-1.6)
    _, _, mlp, scale = build_modules(cfg, 10, 6, 4)
    loc, std = scale(mlp(torch.randn(5, 4, 10)))
    torch.testing.assert_close(loc[..., 2], torch.full((5, 4), -0.5))  # the vote
    torch.testing.assert_close(loc[..., :2], torch.zeros(5, 4, 2))  # the sub-goal offsets
    torch.testing.assert_close(std[0, 0], torch.exp(torch.tensor([-1.6, -1.6, -0.7])))
    with pytest.raises(ConfigError, match="--escape-trigger"):
        TrainConfig(backend="torchrl", trigger_init=-0.5)
    with pytest.raises(ConfigError, match="trigger_init"):
        TrainConfig(backend="torchrl", nominal="escape", action_mode="subgoal",
                    escape_trigger=True, trigger_init=-2.0)


def test_the_trigger_needs_actions_that_use_the_plan_and_defaults_its_window():
    with pytest.raises(ConfigError, match="never use"):
        mlccst_env.parallel_env(num_robots=8, nominal="escape", escape_trigger=True)
    held = mlccst_env.parallel_env(num_robots=8, nominal="escape", escape_trigger=True,
                                   hold_escape=True)  # a hold uses the plan: allowed
    held.reset(seed=0)
    held.step(held.velocity_to_action(np.zeros((8, 2))))
    assert held.action_dim == 3
    sc = held.scenario
    assert EscapePolicy(sc).trigger_window == 20
    assert EscapePolicy(sc, window=10).trigger_window == 10  # never longer than the window


def test_a_policy_of_another_action_size_gets_one_clear_error():
    import gymnasium

    from mlccst_env.experiments.rollout import _check_policy_observation

    env = mlccst_env.parallel_env(num_robots=8)
    box = env.observation_space("robot_0")

    class Model:
        observation_space = box
        action_space = gymnasium.spaces.Box(-1, 1, (3,))

    class Policy:
        model = Model()

        def predict(self, obs, deterministic=True):  # pragma: no cover - never called
            raise AssertionError

    with pytest.raises(ConfigError, match="3 entries per robot but the env takes 2"):
        _check_policy_observation(Policy(), env)
