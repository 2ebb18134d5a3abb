"""``mlccst train --backend rllib``: RLlib's PPO on the project's env and run directory, the
exported policy loaded without ray, and ``mlccst eval`` of such a run.

The training tests need RLlib (``make rllib-check``: its own venv, RLlib pins an older
Gymnasium) and are skipped without it; the config, CLI and exported-policy tests above them
run everywhere (torch for the last ones).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mlccst_env.cli import main as mlccst_main
from mlccst_env.errors import ConfigError
from mlccst_env.training import TrainConfig

# RLlib registers its vector env with gymnasium again for every algorithm it builds
pytestmark = pytest.mark.filterwarnings(
    "ignore:.*Overriding environment rllib-multi-agent-env-v0:UserWarning")

#: the keys of the SB3 backend's train_summary.json (mlccst_env/training/ppo.py)
SB3_SUMMARY_KEYS = {"run_id", "config", "timesteps", "resumed_at", "team_steps", "wall_time_s",
                    "timesteps_per_s", "num_slots", "team_sizes", "episodes", "updates",
                    "shield", "shield_wrappers", "lagrangian", "versions"}
N = 4
TINY = ["--num-robots", str(N), "--max-cycles", "50", "--timesteps", "2048", "--n-steps", "128",
        "--batch-size", "256", "--n-epochs", "2", "--checkpoint-freq", "1024", "--seed", "5",
        "--no-progress", "--backend", "rllib"]


# ---- no RLlib needed


@pytest.mark.parametrize("options", [{"learn_from": "applied"}, {"penalty_ramp": 0.5},
                                     {"cost_limit": 0.3}, {"mixed_sizes": (4, 8), "n_envs": 2},
                                     {"num_cpus": 2, "n_envs": 2}])
def test_sb3_only_options_refused_with_rllib(options):
    TrainConfig(**options)  # fine with the default backend
    with pytest.raises(ConfigError):
        TrainConfig(backend="rllib", **options)


def test_backend_field():
    with pytest.raises(ConfigError, match="backend"):
        TrainConfig(backend="tf")
    assert TrainConfig().backend == "sb3"
    old = TrainConfig().to_dict()
    del old["backend"]  # a train_summary.json written before the field existed
    assert TrainConfig.from_dict(old).backend == "sb3"
    assert TrainConfig.from_dict(TrainConfig(backend="rllib").to_dict()).backend == "rllib"


@pytest.mark.parametrize("flag", [["--num-env-runners", "2"], ["--address", "127.0.0.1:1"],
                                  ["--rllib-policies", "subgroup"]])
def test_rllib_options_need_the_rllib_backend(flag, tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "run"
    assert mlccst_main(["train", "--timesteps", "64", "--out", str(out), *flag]) == 1
    assert "need --backend rllib" in capsys.readouterr().err
    assert not out.exists()


def _fake_export(tmp_path: Path, policies: str, residual: bool = False):
    """An exported policy with random weights, written by the exporter the backend uses."""
    th = pytest.importorskip("torch")
    from mlccst_env.training.rllib_backend import export_policy

    config = TrainConfig(num_robots=N, residual=residual)
    obs_dim, hidden = (54 if residual else 52), list(config.net_arch)
    modules = ["shared"] if policies == "shared" else [f"subgroup_{g}" for g in range(4)]
    gen = th.Generator().manual_seed(0)
    weights = {}
    for k, mid in enumerate(modules):
        sizes = [obs_dim, *hidden, 2]
        weights[mid] = {"layers": [(th.randn(b, a, generator=gen).numpy() * 0.3,
                                    np.full(b, 0.1 * k, dtype=np.float32))
                                   for a, b in zip(sizes[:-1], sizes[1:], strict=True)],
                        "log_std": np.full(2, -1.0, dtype=np.float32)}
    route = None if policies == "shared" else {"by": "subgroup", "slice": [2, 6],
                                               "modules": modules}
    export_policy(weights, tmp_path, config, obs_dim, 2, route, {"backend": "test"})
    return weights, config


def _forward(w: dict, obs: np.ndarray) -> np.ndarray:
    x = obs.astype(np.float64)
    for k, (weight, bias) in enumerate(w["layers"]):
        x = x @ weight.T + bias
        if k < len(w["layers"]) - 1:
            x = np.tanh(x)
    return np.clip(x, -1.0, 1.0)


@pytest.mark.parametrize("policies", ["shared", "subgroup"])
def test_exported_policy_predicts_the_clipped_mean(policies, tmp_path):
    from mlccst_env.training.policy import ExportedPolicy

    weights, _ = _fake_export(tmp_path, policies)
    files = json.loads((tmp_path / "policy.json").read_text())["modules"]
    assert list(files.values()) == (["policy.pt"] if policies == "shared" else
                                    [f"policy_subgroup_{g}.pt" for g in range(4)])
    pol = ExportedPolicy(tmp_path / "policy.json")
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(12, 52)).astype(np.float32)
    groups = np.arange(12) % 4
    obs[:, 2:6] = np.eye(4)[groups]
    act, state = pol.predict(obs)
    assert state is None and act.shape == (12, 2) and np.abs(act).max() <= 1.0
    for i in range(12):
        w = weights["shared" if policies == "shared" else f"subgroup_{groups[i]}"]
        np.testing.assert_allclose(act[i], _forward(w, obs[i]), atol=1e-5)
    np.testing.assert_allclose(pol.predict(obs[3])[0], act[3], atol=1e-6)  # one observation
    noisy, _ = pol.predict(obs, deterministic=False)
    assert not np.allclose(noisy, act) and np.abs(noisy).max() <= 1.0


def test_trained_policy_adds_the_scripted_command_to_an_exported_residual(tmp_path):
    from mlccst_env.training import TrainedPolicy
    from mlccst_env.training.policy import ExportedPolicy
    from mlccst_env.training.residual import compose

    _, config = _fake_export(tmp_path, "shared", residual=True)
    obs = np.random.default_rng(2).uniform(-1, 1, size=(5, 54)).astype(np.float32)
    pol = TrainedPolicy(tmp_path / "policy.json", env_options=config.env_options(),
                        residual=True)
    raw, _ = ExportedPolicy(tmp_path / "policy.json").predict(obs)
    np.testing.assert_allclose(pol.predict(obs)[0], compose(raw, obs[:, -2:]))


# ---- RLlib


@pytest.fixture(scope="module")
def rllib():
    return pytest.importorskip("ray.rllib")


@pytest.fixture(scope="module")
def runs(rllib, tmp_path_factory):
    """Two tiny runs through the CLI: local sampling (shared residual policy), and two env
    runners with one policy per subgroup."""
    root = tmp_path_factory.mktemp("rllib")
    out = {"local": root / "local", "runners": root / "runners"}
    assert mlccst_main(["train", *TINY, "--residual", "--out", str(out["local"])]) == 0
    assert mlccst_main(["train", *TINY, "--num-env-runners", "2", "--rllib-policies",
                        "subgroup", "--out", str(out["runners"])]) == 0
    return out


def _summary(run: Path) -> dict:
    return json.loads((run / "train_summary.json").read_text())


@pytest.mark.parametrize("name", ["local", "runners"])
def test_rllib_run_directory(runs, name):
    run = runs[name]
    s = _summary(run)
    assert SB3_SUMMARY_KEYS <= set(s)
    assert s["config"]["backend"] == "rllib" and s["timesteps"] >= 2048
    assert (run / "run.json").is_file() and (run / "policy.json").is_file()
    assert (run / "rllib_checkpoint").is_dir()
    assert any((run / "checkpoints").glob("rllib_*_steps"))
    assert not list(run.parent.glob(f".{run.name}.*"))  # committed: no staging dir left
    copies = 1 if name == "local" else 2
    assert s["team_sizes"] == [N] * copies
    assert s["rllib"]["num_env_runners"] == (0 if name == "local" else 2)
    assert {e["copy"] for e in s["episodes"]} == set(range(copies))
    assert all(e["length"] == 50 for e in s["episodes"])
    ts = [e["timesteps"] for e in s["episodes"]]
    assert ts == sorted(ts) and ts[-1] <= s["timesteps"]
    sh = s["shield"]
    assert sh["steps"] == s["team_steps"] == s["timesteps"] // N
    assert sh["collisions"] == sh["disconnections"] == 0
    assert s["shield_wrappers"]["steps"] == sh["steps"]
    assert s["shield_wrappers"]["intervened"] == sh["intervened"]
    assert s["updates"] and "value_loss" in s["updates"][-1]
    spec = json.loads((run / "policy.json").read_text())
    assert spec["modules"] == ({"shared": "policy.pt"} if name == "local" else
                               {f"subgroup_{g}": f"policy_subgroup_{g}.pt" for g in range(4)})


def test_rllib_run_refused_without_overwrite(runs, capsys):
    run = runs["local"]
    before = _summary(run)["run_id"]
    assert mlccst_main(["train", *TINY, "--out", str(run)]) == 1
    assert "--overwrite" in capsys.readouterr().err
    assert _summary(run)["run_id"] == before


@pytest.mark.parametrize("name", ["local", "runners"])
def test_eval_of_an_rllib_run(runs, name, tmp_path):
    out = tmp_path / "eval"
    assert mlccst_main(["eval", str(runs[name]), "--seeds", "2000-2001", "--horizons", "50",
                        "--no-animation", "--no-progress", "--out", str(out)]) == 0
    stats = json.loads((out / "eval_summary.json").read_text())["stats"]["50"]
    assert stats["collision_steps"]["trained"] == 0
    assert stats["disconnected_steps"]["trained"] == 0


@pytest.mark.parametrize("name", ["local", "runners"])
def test_load_trained_without_ray(runs, name):
    code = ("import sys; sys.modules['ray'] = None\n"  # any `import ray` now fails
            "from mlccst_env.training import load_trained\n"
            f"policy, env = load_trained({str(runs[name])!r})\n"
            "obs, _ = env.reset(seed=0)\n"
            "while env.agents:\n"
            "    obs, *_ = env.step(policy.predict(obs)[0])\n"
            "print(type(policy.model).__name__, policy.residual)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["ExportedPolicy", str(name == "local")]


@pytest.mark.parametrize("name", ["local", "runners"])
def test_exported_policy_equals_rllib_module(runs, name):
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    from mlccst_env.training import load_trained
    from mlccst_env.training.policy import ExportedPolicy

    run = runs[name]
    exported = ExportedPolicy(run / "policy.json")
    policy, env = load_trained(run)
    obs_dict, _ = env.reset(seed=11)
    rows = []
    for _ in range(20):
        rows.extend(obs_dict.values())
        obs_dict, *_ = env.step(policy.predict(obs_dict)[0])
    obs = np.stack(rows).astype(np.float32)
    obs = np.concatenate([obs, obs + np.random.default_rng(0).normal(0, 0.5, obs.shape)
                          .astype(np.float32)])  # and off the states visited
    if name == "runners":  # keep each row's subgroup one-hot exact
        obs[len(rows):, 2:6] = obs[:len(rows), 2:6]
    groups = np.argmax(obs[:, 2:6], axis=1)
    mine, _ = exported.predict(obs)
    for mid in json.loads((run / "policy.json").read_text())["modules"]:
        module = RLModule.from_checkpoint(
            (run / "rllib_checkpoint" / "learner_group" / "learner" / "rl_module" / mid)
            .resolve())
        sel = np.ones(len(obs), bool) if mid == "shared" else groups == int(mid.split("_")[1])
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.as_tensor(obs[sel])})
        dist = module.get_inference_action_dist_cls().from_logits(
            out[Columns.ACTION_DIST_INPUTS])
        ref = np.clip(dist.to_deterministic().sample().numpy(), -1.0, 1.0)
        assert sel.any()
        np.testing.assert_allclose(mine[sel], ref, atol=1e-5)


def _stopped_run(out: Path, config: TrainConfig, timesteps: int, options):
    """``config``'s run trained to ``timesteps`` in its partial directory, never committed:
    what a stop after that checkpoint leaves; returns the first part's result."""
    from mlccst_env.training.rllib_backend import learn
    from mlccst_env.training.rundir import TrainRunDir

    rundir = TrainRunDir(out)
    rundir.open(config.to_dict())
    return learn(config.replace(timesteps=timesteps), rundir, options)


def test_rllib_run_resumes_from_its_checkpoint(rllib, tmp_path):
    """A run stopped after its 1024-step checkpoint (here: trained to 1024 of 2048 steps in
    its partial directory, never committed) continues from it with its module layout."""
    from mlccst_env.training import train
    from mlccst_env.training.rllib_backend import RLlibOptions

    config = TrainConfig(num_robots=N, max_cycles=50, timesteps=2048, n_steps=128,
                         batch_size=256, n_epochs=2, checkpoint_freq=512, seed=2,
                         progress=False, backend="rllib")
    out = tmp_path / "run"
    first = _stopped_run(out, config, 1024, RLlibOptions(policies="subgroup"))
    assert first.summary["timesteps"] == 1024 and not out.exists()
    res = train(TrainConfig(backend="rllib"), out_dir=out, resume=True)
    s = _summary(out)
    assert s["resumed_at"] == 1024 and s["timesteps"] == 2048
    assert s["config"] == config.to_dict() and s["rllib"]["policies"] == "subgroup"
    assert s["episodes"][:len(first.summary["episodes"])] == first.summary["episodes"]
    assert len(s["episodes"]) == 2048 // (N * 50) and s["team_steps"] == 2048 // N
    assert (out / "policy_subgroup_0.pt").is_file() and res.files["model"] == out / "policy.json"


def test_rllib_resume_from_a_damaged_checkpoint_names_it(rllib, tmp_path):
    """A truncated file of the newest checkpoint, or a state file that is not an object: one
    error naming the checkpoint and what to do, the partial run kept."""
    from mlccst_env.errors import InputError
    from mlccst_env.training import train
    from mlccst_env.training.rllib_backend import RLlibOptions
    from mlccst_env.training.rundir import unfinished_runs

    config = TrainConfig(num_robots=N, max_cycles=50, timesteps=1024, n_steps=128,
                         batch_size=256, n_epochs=1, checkpoint_freq=512, seed=3,
                         progress=False, backend="rllib")
    out = tmp_path / "run"
    _stopped_run(out, config, 512, RLlibOptions())
    (part,) = unfinished_runs(out)
    ckpt = part / "checkpoints" / "rllib_512_steps"
    pickles = [p for p in ckpt.rglob("*.pkl") if p.stat().st_size > 16]
    assert pickles
    for p in pickles:
        p.write_bytes(p.read_bytes()[:16])
    with pytest.raises(InputError, match="cannot resume from checkpoint .*rllib_512_steps.*"
                                         "state_512.json"):
        train(config, out_dir=out, resume=True)
    (part / "checkpoints" / "state_512.json").write_text("[]")
    with pytest.raises(InputError, match="state_512.json holds a JSON list"):
        train(config, out_dir=out, resume=True)
    assert unfinished_runs(out) == [part]  # kept for the user
    with pytest.raises(ConfigError, match="rllib takes an RLlibOptions"):
        train(config, out_dir=None, rllib={"policies": "shared"})
