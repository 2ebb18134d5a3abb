"""The training options of the RL issue (residual, Lagrangian, mixed sizes, episode lengths)
and the training run directory (refused, staged, resumable), each a smoke run of a few
thousand timesteps."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
th = pytest.importorskip("torch")

from mlccst_env.experiments.outputs import RunDirError, verify_run  # noqa: E402
from mlccst_env.training import TrainConfig, TrainedPolicy, load_trained, train  # noqa: E402
from mlccst_env.training.adapter import make_vec_env  # noqa: E402
from mlccst_env.training.callbacks import PIDLagrangian  # noqa: E402
from mlccst_env.training.residual import compose  # noqa: E402
from mlccst_env.training.rundir import unfinished_runs  # noqa: E402
from mlccst_env.training.seeds import SELECTION_SEEDS, TEST_SEEDS  # noqa: E402

TINY = TrainConfig(num_robots=4, max_cycles=40, timesteps=1024, n_steps=64, batch_size=128,
                   n_epochs=1, checkpoint_freq=512, progress=False, seed=1)


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


def test_seed_ranges_are_disjoint_and_large_enough():
    assert not set(SELECTION_SEEDS) & set(TEST_SEEDS)
    assert len(TEST_SEEDS) >= 20 and len(SELECTION_SEEDS) >= 20


def test_residual_policy_starts_as_the_scripted_policy(tmp_path):
    """Output layer at zero: the residual is 0 everywhere, so the training env commands the
    scripted policy, and a saved residual run evaluates as the scripted command plus its
    residual (TrainedPolicy adds it)."""
    import stable_baselines3 as sb3

    from mlccst_env.training.residual import zero_output_layer

    cfg = TINY.replace(residual=True)
    vec = make_vec_env(cfg)
    model = sb3.PPO("MlpPolicy", vec, n_steps=16, batch_size=16, device="cpu")
    zero_output_layer(model.policy)
    obs = vec.reset()
    act, _ = model.predict(obs, deterministic=True)
    assert np.all(act == 0)
    shield = vec.shields()[0]
    scripted = obs[:4, -2:].copy()
    vec.step(act)
    np.testing.assert_allclose(shield.last_nominal / 0.2, scripted, atol=1e-6)
    vec.close()
    res = train(cfg, out_dir=tmp_path / "res")
    policy, env = load_trained(tmp_path / "res")
    assert policy.residual and policy.env_options["scripted"]
    obs, _ = env.reset(seed=0)
    batch = np.stack([obs[a] for a in env.possible_agents])
    raw, _ = res.model.predict(batch, deterministic=True)
    np.testing.assert_allclose(policy.predict(batch)[0], compose(raw, batch[:, -2:]))
    np.testing.assert_allclose(compose([0.5, -0.5], [0.8, -0.2]), [1.0, -0.7])
    with pytest.raises(Exception, match="scripted=True"):
        TrainedPolicy(res.model, env_options={}, residual=True)


def test_pid_lagrangian_raises_the_multiplier_only_above_the_limit():
    class Shield:
        intervention_penalty = 0.0

    from types import SimpleNamespace

    lag = PIDLagrangian([Shield()], limit=0.2, gains=(1.0, 0.5, 0.0))
    lag.model = SimpleNamespace(logger=SimpleNamespace(record=lambda *a, **k: None))
    lag.num_timesteps = 0

    def rollout(cost):
        lag._on_rollout_start()
        lag.locals = {"infos": [{"train": {"corrected": c}} for c in cost]}
        lag._on_step()
        lag._on_rollout_end()
        return lag.multiplier

    assert rollout([0, 0, 0, 0, 0]) == 0.0  # below the limit: no price
    m1 = rollout([1, 1, 0, 0, 0])  # 0.4 > 0.2: e = 0.2, I = 0.1, lambda = 0.3
    assert m1 == pytest.approx(0.3)
    m2 = rollout([1, 1, 0, 0, 0])
    assert m2 == pytest.approx(0.4)  # the integral keeps growing while above
    assert rollout([0] * 5) == pytest.approx(0.0)  # e = -0.2: I = 0, lambda = max(0, -0.2)
    lag._on_rollout_start()
    assert lag.shields[0].intervention_penalty == 0.0
    with pytest.raises(Exception, match="cost_limit"):
        TrainConfig(cost_limit=0.1, intervention_penalty=1.0)


def test_lagrangian_run_records_the_multiplier(tmp_path):
    res = train(TINY.replace(cost_limit=0.0, lagrangian_gains=(1.0, 1.0, 0.0)),
                out_dir=tmp_path / "lag")
    hist = res.summary["lagrangian"]
    assert hist and all(h["lambda"] >= 0 for h in hist)
    assert hist[-1]["lambda"] > 0  # limit 0: every corrected step raises it


def test_mixed_sizes_train_one_policy_on_two_team_sizes(tmp_path):
    cfg = TINY.replace(num_robots=8, mixed_sizes=(8, 12), n_envs=2, neighbours=0,
                       own_neighbours=2, other_neighbours=3, episode_lengths=(20, 30))
    vec = make_vec_env(cfg)
    assert vec.team_sizes == [8, 12] and vec.num_envs == 20
    vec.close()
    res = train(cfg, out_dir=tmp_path / "mixed")
    eps = res.summary["episodes"]
    assert {e["num_robots"] for e in eps} == {8, 12}
    assert all(20 <= e["length"] <= 30 for e in eps)
    assert len({e["length"] for e in eps}) > 1  # drawn, not fixed
    for n in (8, 16):
        policy, env = load_trained(tmp_path / "mixed", num_robots=n)
        obs, _ = env.reset(seed=0)
        env.step(policy.predict(obs)[0])
    with pytest.raises(Exception, match="n_envs"):
        TrainConfig(mixed_sizes=(8, 16), n_envs=1)


def test_training_refuses_a_used_out_and_overwrite_replaces_it(tmp_path):
    out = tmp_path / "run"
    first = train(TINY, out_dir=out)
    man = verify_run(out)
    assert man["kind"] == "train" and man["run_id"] == first.summary["run_id"]
    before = (out / "final_model.zip").read_bytes()
    with pytest.raises(RunDirError, match="holds a train run"):
        train(TINY.replace(seed=2), out_dir=out)
    assert (out / "final_model.zip").read_bytes() == before  # nothing of it touched
    second = train(TINY.replace(seed=2), out_dir=out, overwrite=True)
    assert verify_run(out)["run_id"] == second.summary["run_id"] != first.summary["run_id"]
    assert sorted(p.name for p in (out / "tb").iterdir()) == ["ppo_1"]  # no ppo_2 beside it
    assert not unfinished_runs(out)


def _train_cli(out, *extra, wait=None):
    cmd = [sys.executable, "-m", "mlccst_env", "train", "--num-robots", "4", "--max-cycles",
           "40", "--n-steps", "64", "--batch-size", "128", "--n-epochs", "1", "--timesteps",
           "200000", "--checkpoint-freq", "256", "--no-progress", "--out", str(out), *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_ctrl_c_keeps_a_resumable_run_and_resume_finishes_it(tmp_path):
    out = tmp_path / "run"
    p = _train_cli(out)
    deadline = time.time() + 120
    while time.time() < deadline:  # wait for two checkpoints
        part = unfinished_runs(out)
        if part and len(list((part[0] / "checkpoints").glob("state_*.json"))) >= 2:
            break
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "--resume" in err and not out.exists()  # --out untouched: nothing half-written
    part = unfinished_runs(out)
    assert len(part) == 1
    with pytest.raises(RunDirError, match="unfinished training run"):
        train(TINY, out_dir=out)
    stored = json.loads((part[0] / "train_state.json").read_text())["config"]
    short = TrainConfig.from_dict(stored).replace(timesteps=1536)  # shorten the stored run
    state = json.loads((part[0] / "train_state.json").read_text())
    state["config"] = short.to_dict()
    (part[0] / "train_state.json").write_text(json.dumps(state))
    res = train(TINY, out_dir=out, resume=True)
    assert res.summary["resumed_at"] >= 512 and res.summary["timesteps"] >= 1536
    assert res.summary["config"]["timesteps"] == 1536  # the stored configuration
    assert verify_run(out)["kind"] == "train" and not unfinished_runs(out)
    with pytest.raises(RunDirError, match="no unfinished"):
        train(TINY, out_dir=out, resume=True)


def test_train_errors_name_the_problem(tmp_path, capsys):
    from mlccst_env.cli import main

    assert main(["eval", str(tmp_path / "missing")]) == 1
    err = capsys.readouterr().err
    assert "does not exist" in err and "Errno" not in err
    assert main(["train", "--resume", "--overwrite", "--out", str(tmp_path / "x")]) == 1
    assert "give one of them" in capsys.readouterr().err
    os.makedirs(tmp_path / "foreign")
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    assert main(["train", "--timesteps", "64", "--out", str(tmp_path / "foreign")]) == 1
    assert "not an mlccst run" in capsys.readouterr().err
    assert (tmp_path / "foreign" / "notes.txt").read_text() == "mine"
    assert Path(tmp_path / "foreign").is_dir()


def test_the_multiplier_reaches_the_shield_through_the_residual_wrapper():
    """The penalty weights are set on the shield itself: a wrapper in between forwards
    attribute reads, so setting them on it would change nothing."""
    from mlccst_env.wrappers import MLCCSTShield

    vec = make_vec_env(TINY.replace(residual=True, cost_limit=0.1))
    shields = vec.shields()
    assert all(type(s) is MLCCSTShield for s in shields)
    vec.close()


def test_a_run_too_short_for_an_episode_plots_without_a_warning(tmp_path, recwarn):
    pytest.importorskip("matplotlib")
    res = train(TINY.replace(timesteps=64, n_steps=16, max_cycles=1000, checkpoint_freq=0),
                out_dir=tmp_path / "short")
    assert res.summary["episodes"] == [] and (tmp_path / "short" / "learning_curve.png").is_file()
    assert not [w for w in recwarn if "matplotlib" in str(w.filename) or "legend"
                in str(w.message)]


def test_a_summary_from_before_v2_loads_as_a_v1_run():
    old = TINY.to_dict()
    old.pop("env_version")
    cfg = TrainConfig.from_dict(old)
    assert cfg.env_version == 1
    assert cfg.env_options() == {"slots": "even", "reward": "slot"}
    assert TrainConfig.from_dict(TINY.to_dict()).env_version == 2


def test_an_interrupt_that_surfaces_through_c_code_still_names_resume(tmp_path, monkeypatch,
                                                                      capsys):
    """A SIGINT handled while numba's dispatcher runs reaches the caller as a SystemError
    chained to the interrupt (``errors.interrupt_of``): train still says how to resume."""
    from mlccst_env import cli
    from mlccst_env.experiments.workers import Interrupted
    from mlccst_env.training import ppo

    def interrupted(*args, **kwargs):
        try:
            raise Interrupted()
        except Interrupted as exc:
            raise SystemError("<numba dispatcher> returned a result with an exception set") \
                from exc

    monkeypatch.setattr(ppo, "train", interrupted)
    rc = cli.main(["train", "--num-robots", "4", "--timesteps", "256", "--no-progress",
                   "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc == 130
    assert "--resume --out" in err and "interrupted by SIGINT" in err
