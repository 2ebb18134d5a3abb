"""``mlccst train --backend torchrl``: MAPPO / IPPO from TorchRL's pieces on the batched env,
in the run directory of the other backends, exported as plain torch for ``mlccst eval`` and
``load_trained``. Tiny trainings (a few seconds each)."""

from __future__ import annotations

import json

import numpy as np
import pytest

th = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from mlccst_env.cli import main as mlccst_main  # noqa: E402
from mlccst_env.errors import ConfigError  # noqa: E402
from mlccst_env.experiments.outputs import RunDirError, verify_run  # noqa: E402
from mlccst_env.training import TrainConfig, TrainedPolicy, load_trained, train  # noqa: E402
from mlccst_env.training import torchrl_backend as tb  # noqa: E402
from mlccst_env.training.rundir import unfinished_runs  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py

N = 4
#: one rollout = 2 copies x 16 steps x 4 robots = 128 robot-steps
TINY = TrainConfig(backend="torchrl", num_robots=N, max_cycles=30, n_envs=2, n_steps=16,
                   batch_size=32, n_epochs=2, timesteps=512, checkpoint_freq=256,
                   progress=False, seed=3, residual=True, held_edges=2,
                   episode_lengths=(10, 20), gamma=0.995, log_std_init=-1.6)
SUMMARY_KEYS = {"run_id", "config", "timesteps", "resumed_at", "team_steps", "wall_time_s",
                "timesteps_per_s", "num_slots", "team_sizes", "episodes", "updates",
                "shield", "shield_wrappers", "lagrangian", "versions", "torchrl"}
CLI = ["train", "--backend", "torchrl", "--num-robots", str(N), "--max-cycles", "30",
       "--n-envs", "2", "--n-steps", "16", "--batch-size", "32", "--n-epochs", "2",
       "--timesteps", "512", "--checkpoint-freq", "256", "--seed", "3", "--residual",
       "--held-edges", "2", "--episode-lengths", "10", "20", "--gamma", "0.995",
       "--log-std-init", "-1.6", "--no-progress"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One tiny MAPPO run through the command line."""
    th.set_num_threads(1)
    out = tmp_path_factory.mktemp("torchrl") / "mappo"
    assert mlccst_main([*CLI, "--out", str(out)]) == 0
    return out


def test_a_tiny_mappo_run_writes_the_run_directory_of_the_other_backends(run):
    man = verify_run(run)
    assert man["kind"] == "train"
    for name in ("policy.json", "policy.pt", tb.FINAL_CHECKPOINT, "train_summary.json",
                 "learning_curve.png"):
        assert (run / name).is_file(), name
    assert sorted(p.name for p in (run / "checkpoints").glob("torchrl_*_steps.pt")) == [
        "torchrl_256_steps.pt", "torchrl_512_steps.pt"]
    s = json.loads((run / "train_summary.json").read_text())
    assert set(s) == SUMMARY_KEYS
    cfg = TrainConfig.from_dict(s["config"])
    assert cfg == TINY
    assert s["timesteps"] == 512 and s["team_steps"] == 512 // N
    assert s["torchrl"]["loss"] == "MAPPOLoss"
    assert s["torchrl"]["critic_inputs"] == ["observation", "state"]
    assert len(s["updates"]) == 4  # 512 / 128 robot-steps per rollout
    assert all(np.isfinite(u["value_loss"]) for u in s["updates"])
    # episodes were truncated at their drawn lengths, and the shield kept the team safe
    assert s["episodes"] and all(10 <= e["length"] <= 20 for e in s["episodes"])
    assert {e["copy"] for e in s["episodes"]} == {0, 1}
    assert s["shield"]["collisions"] == 0 and s["shield"]["disconnections"] == 0
    assert s["shield"]["steps"] == sum(s["shield"]["status_counts"].values())


def test_the_export_is_the_trained_actor_and_eval_and_load_trained_read_it(run, tmp_path):
    from tensordict.nn import InteractionType, set_interaction_type

    actor, _, _ = tb.load_networks(run)
    cfg = TrainConfig.from_dict(json.loads((run / "train_summary.json").read_text())["config"])
    env = tb.make_env(cfg, seed=11)
    td = env.reset()
    with th.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        mean = actor(td.clone())[("robot", "loc")].numpy()
    obs = td[("robot", "observation")].numpy()
    policy = TrainedPolicy(run)  # the plain-torch export, residual from the run
    assert policy.residual
    got, _ = policy.predict(obs.reshape(-1, obs.shape[-1]))
    np.testing.assert_allclose(got, np.clip(mean.reshape(-1, 2), -1, 1), atol=1e-5)
    # training moved the residual away from the scripted command (its mean layer started at 0)
    assert np.abs(mean - obs[..., -2:]).max() > 1e-4
    env.close()
    # load_trained drives the env it was trained in; mlccst eval compares it with scripted
    pol, penv = load_trained(run)
    o, _ = penv.reset(seed=0)
    for _ in range(3):
        o, *_ = penv.step(pol.predict(o)[0])
    out = tmp_path / "eval"
    assert mlccst_main(["eval", str(run), "--seeds", "1000,1001", "--horizons", "20", "40",
                        "--no-animation", "--no-progress", "--out", str(out)]) == 0
    stats = json.loads((out / "eval_summary.json").read_text())["stats"]
    assert set(stats) == {"20", "40"}
    assert "team_success" in stats["40"] and "first_success_step" in stats["40"]


def test_the_summary_reports_the_largest_applied_speed(run):
    """As the SB3 and RLlib backends: the largest speed the shield let a robot drive at
    (it stayed at its start value 0.0), never above u_max."""
    s = json.loads((run / "train_summary.json").read_text())["shield"]
    assert 0.0 < s["max_applied_speed"] <= 0.2 * (1 + 1e-6)


RANDOM = TrainConfig(backend="torchrl", num_robots=N, max_cycles=20, n_envs=2, n_steps=16,
                     batch_size=32, n_epochs=1, timesteps=256, checkpoint_freq=0,
                     progress=False, seed=5)


@pytest.mark.parametrize("scenario", ["random", "random:3"])
def test_torchrl_trains_on_generated_maps(tmp_path, scenario):
    """``mlccst train --backend torchrl --scenario random`` loaded 'random' as a file (and
    left a .partial that blocked the same --out): every backend takes random / random:S."""
    out = tmp_path / "maps"
    args = ["train", "--backend", "torchrl", "--scenario", scenario, "--num-robots", str(N),
            "--max-cycles", "20", "--n-envs", "2", "--n-steps", "16", "--batch-size", "32",
            "--n-epochs", "1", "--timesteps", "256", "--checkpoint-freq", "0", "--seed", "5",
            "--no-progress", "--out", str(out)]
    if scenario == "random":  # and the next maps made ahead in a worker process
        args += ["--map-workers", "1"]
    assert mlccst_main(args) == 0
    assert verify_run(out)["kind"] == "train" and not unfinished_runs(out)
    s = json.loads((out / "train_summary.json").read_text())
    assert s["config"]["scenario"] == scenario and s["timesteps"] == 256
    assert s["config"]["map_workers"] == (1 if scenario == "random" else 0)
    assert s["episodes"] and s["shield"]["steps"] == 256 // N


def test_a_failed_start_leaves_nothing_that_blocks_the_same_out(tmp_path, monkeypatch):
    """A run that fails before its first checkpoint removes its partial directory (nothing
    to resume), for the torchrl and SB3 backends alike; one with a checkpoint keeps it."""
    from mlccst_env.training import adapter

    def broken(*args, **kwargs):
        raise ConfigError("the backend refused the settings")

    out = tmp_path / "run"
    for module, name, cfg in ((tb, "make_env", RANDOM), (adapter, "make_vec_env",
                                                          TrainConfig(num_robots=N))):
        with monkeypatch.context() as m:
            m.setattr(module, name, broken)
            with pytest.raises(ConfigError, match="refused the settings"):
                train(cfg, out_dir=out)
        assert not unfinished_runs(out) and not out.exists(), cfg.backend
    real = tb.write_json

    def fail_after_first_checkpoint(path, data):
        real(path, data)
        raise RuntimeError("disk went away")

    monkeypatch.setattr(tb, "write_json", fail_after_first_checkpoint)
    with pytest.raises(RuntimeError, match="disk went away"):
        train(RANDOM.replace(checkpoint_freq=128), out_dir=out)
    assert len(unfinished_runs(out)) == 1  # its checkpoint: --resume continues it


def test_a_used_out_is_refused_without_overwrite(run, capsys):
    before = (run / "policy.pt").read_bytes()
    assert mlccst_main([*CLI, "--out", str(run)]) == 1
    assert "holds a train run" in capsys.readouterr().err
    assert (run / "policy.pt").read_bytes() == before


def test_an_interrupted_run_resumes_from_its_last_checkpoint(tmp_path, monkeypatch):
    out = tmp_path / "run"
    real = tb.write_json
    calls = []

    def stop_after_first_checkpoint(path, data):
        real(path, data)
        calls.append(path)
        raise KeyboardInterrupt

    monkeypatch.setattr(tb, "write_json", stop_after_first_checkpoint)
    with pytest.raises(KeyboardInterrupt):
        train(TINY, out_dir=out)
    monkeypatch.setattr(tb, "write_json", real)
    assert not out.exists() and len(calls) == 1
    part = unfinished_runs(out)
    assert len(part) == 1
    with pytest.raises(RunDirError, match="unfinished training run"):
        train(TINY, out_dir=out)
    stored = json.loads((part[0] / "checkpoints" / "state_256.json").read_text())
    res = train(TINY.replace(seed=99), out_dir=out, resume=True)  # the stored config wins
    s = res.summary
    assert s["resumed_at"] == 256 and s["timesteps"] == 512
    assert s["config"]["seed"] == 3
    assert s["updates"][:2] == stored["recorder"]["updates"]  # the records continue
    assert [u["timesteps"] for u in s["updates"]] == [128, 256, 384, 512]
    assert verify_run(out)["kind"] == "train" and not unfinished_runs(out)


def test_mappo_critic_sees_the_team_state_and_ippo_critic_does_not():
    from tensordict import TensorDict

    obs_dim, state_dim = 7, 3 * 2 * N
    td = TensorDict({("robot", "observation"): th.randn(5, N, obs_dim),
                     "state": th.randn(5, state_dim)}, batch_size=[5])
    other = td.clone()
    other["state"] = th.randn(5, state_dim)
    values = {}
    for critic_kind in ("mappo", "ippo"):
        cfg = TINY.replace(critic=critic_kind)
        _, critic, _, _ = tb.build_modules(cfg, obs_dim, state_dim, N)
        a = critic(td.clone())[("robot", "state_value")]
        b = critic(other.clone())[("robot", "state_value")]
        assert a.shape == (5, N, 1)
        values[critic_kind] = float((a - b).abs().max().detach())
    assert values["mappo"] > 1e-3  # a centralised critic: the team's state moves it
    assert values["ippo"] == 0.0


def test_residual_actor_starts_at_the_scripted_command():
    from tensordict import TensorDict
    from tensordict.nn import InteractionType, set_interaction_type

    actor, _, _, scale = tb.build_modules(TINY, 9, 6 * N, N)
    obs = th.randn(3, N, 9)
    with th.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        out = actor(TensorDict({("robot", "observation"): obs}, batch_size=[3]))
    th.testing.assert_close(out[("robot", "loc")], obs[..., -2:])
    th.testing.assert_close(out[("robot", "scale")],
                            th.full((3, N, 2), float(np.exp(-1.6))))


def test_drawn_episode_lengths_truncate_each_copy_at_its_own_length():
    cfg = TINY.replace(n_envs=3, episode_lengths=(4, 7), residual=False, held_edges=0)
    env = tb.make_env(cfg, seed=0)
    td = env.rollout(40, break_when_any_done=False)
    done = td[("next", "done")][..., 0].numpy()  # (B, T)
    group_done = td[("next", "robot", "done")][..., 0].numpy()
    assert (group_done == done[..., None]).all()
    lengths = []
    for k in range(3):
        ends = np.flatnonzero(done[k]) + 1
        lengths += np.diff(np.concatenate([[0], ends])).tolist()
    assert all(4 <= n <= 7 for n in lengths) and len(set(lengths)) > 1
    env.close()


def test_the_lagrangian_charges_corrected_robot_steps():
    from tensordict import TensorDict

    lag = tb._Lagrangian(0.2, (1.0, 0.05, 0.0))
    corrected = th.tensor([[1.0, 0.0], [1.0, 1.0]])
    data = TensorDict({("next", "robot", "reward"): th.ones(2, 2, 1),
                       ("next", "robot", "info", "shield_corrected"): corrected},
                      batch_size=[2])
    assert lag.apply(data) == pytest.approx(0.75)
    assert th.equal(data[("next", "robot", "reward")], th.ones(2, 2, 1))  # lambda still 0
    lag.update(0.75, 128)
    assert lag.multiplier == pytest.approx(0.55 + 0.0275)
    lag.apply(data)
    th.testing.assert_close(data[("next", "robot", "reward")][..., 0],
                            1.0 - lag.multiplier * corrected)


@pytest.mark.parametrize("options", [{"learn_from": "applied"}, {"penalty_ramp": 0.5},
                                     {"mixed_sizes": (4, 8), "n_envs": 2},
                                     {"num_cpus": 2, "n_envs": 2}])
def test_options_the_torchrl_backend_lacks_are_refused(options):
    with pytest.raises(ConfigError, match="torchrl"):
        TrainConfig(backend="torchrl", **options)


def test_map_workers_belong_to_the_torchrl_backend():
    with pytest.raises(ConfigError, match="map_workers"):
        TrainConfig(map_workers=1)
    with pytest.raises(ConfigError, match="map_workers"):
        TrainConfig(backend="torchrl", map_workers=-1)


def test_critic_options_belong_to_the_torchrl_backend():
    with pytest.raises(ConfigError, match="critic"):
        TrainConfig(critic="ippo")
    with pytest.raises(ConfigError, match="critic"):
        TrainConfig(backend="rllib", value_norm=False)
    with pytest.raises(ConfigError, match="critic"):
        TrainConfig(backend="torchrl", critic="qmix")
    old = TrainConfig().to_dict()
    del old["critic"], old["value_norm"]  # a summary from before the fields
    assert TrainConfig.from_dict(old).critic == "mappo"


def test_mlccst_eval_takes_a_torchrl_checkpoint(run, tmp_path, capsys):
    """``mlccst eval RUN/checkpoints/torchrl_<t>_steps.pt`` evaluates that checkpoint (its
    actor exported once beside it) instead of failing in SB3's loader."""
    ckpt = run / "checkpoints" / "torchrl_256_steps.pt"
    out = tmp_path / "ev"
    assert mlccst_main(["eval", str(ckpt), "--seeds", "0", "--horizons", "4",
                        "--no-animation", "--no-progress", "--out", str(out)]) == 0
    exported = run / "checkpoints" / "export_256"
    assert (exported / "policy.json").is_file()
    assert "exported the checkpoint's actor" in capsys.readouterr().err
    summary = json.loads((out / "eval_summary.json").read_text())
    x = np.random.default_rng(1).normal(size=(3, TrainedPolicy(run).model.obs_dim))
    x = x.astype(np.float32)
    np.testing.assert_allclose(TrainedPolicy(exported).predict(x)[0],
                               TrainedPolicy(tb.export_checkpoint(ckpt, tmp_path / "c"))
                               .predict(x)[0])
    assert summary["seeds"] == [0]


def test_a_checkpoint_exports_as_an_evaluable_run(run, tmp_path):
    x = np.random.default_rng(0).normal(size=(6, TrainedPolicy(run).model.obs_dim))
    x = x.astype(np.float32)
    final = TrainedPolicy(run).predict(x)[0]
    last = tb.export_checkpoint(run / "checkpoints" / "torchrl_512_steps.pt", tmp_path / "c512")
    np.testing.assert_allclose(TrainedPolicy(last).predict(x)[0], final, atol=1e-6)
    first = tb.export_checkpoint(run / "checkpoints" / "torchrl_256_steps.pt", tmp_path / "c256")
    summary = json.loads((first / "train_summary.json").read_text())
    assert summary["timesteps"] == 256 and TrainConfig.from_dict(summary["config"]) == TINY
    assert np.abs(TrainedPolicy(first).predict(x)[0] - final).max() > 1e-6  # an earlier policy
    pol, env = load_trained(first)
    assert pol.residual and env.unwrapped.obs_layout.dim == x.shape[1]


def test_the_shared_mlp_is_torchrls_multiagent_mlp_bit_for_bit():
    """The plain shared MLP against its oracle, TorchRL's MultiAgentMLP(share_params=True,
    centralized=False): from the same seed the same initial weights and generator state,
    the same state-dict keys (checkpoints of either load into the other), outputs and
    gradients."""
    from torchrl.modules import MultiAgentMLP

    from mlccst_env.training.torchrl_modules import _init_mlp, _modules_classes

    _, _, shared_mlp = _modules_classes()
    th.manual_seed(0)
    ref = MultiAgentMLP(n_agent_inputs=20, n_agent_outputs=3, n_agents=N, centralized=False,
                        share_params=True, depth=2, num_cells=[16, 16],
                        activation_class=th.nn.Tanh)
    _init_mlp(ref.get_stateful_net(copy=True), 0.01)  # the stateful view shares its params
    after_ref = th.rand(4)
    th.manual_seed(0)
    mlp = shared_mlp(20, 3, [16, 16])
    _init_mlp(mlp, 0.01)
    assert th.equal(th.rand(4), after_ref)
    want, got = ref.state_dict(), mlp.state_dict()
    assert sorted(want) == sorted(got)
    assert all(th.equal(want[k], got[k]) for k in want)
    x = th.randn(7, N, 20)
    y_ref, y = ref(x), mlp(x)
    assert th.equal(y_ref, y)
    y_ref.square().sum().backward()
    y.square().sum().backward()
    for p_ref, p in zip(ref.parameters(), mlp.parameters(), strict=True):
        assert th.equal(p_ref.grad, p.grad)
