"""RL training with the shield in the loop (issue 5): adapter, smoke training, reload,
determinism, safety during training, learning from the applied action, --eval."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")
th = pytest.importorskip("torch")

from shipped import drive_safely  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

from mlccst_env.cli import main as mlccst_main  # noqa: E402
from mlccst_env.cli.training import train_py_main  # noqa: E402
from mlccst_env.errors import ConfigError  # noqa: E402
from mlccst_env.training import TrainConfig, TrainedPolicy, load_trained, train  # noqa: E402
from mlccst_env.training.adapter import make_vec_env  # noqa: E402

N = 4
OBS_DIM = 52
U_MAX = 0.2
SMOKE = TrainConfig(num_robots=N, max_cycles=64, timesteps=2048, n_steps=128, batch_size=256,
                    n_epochs=2, checkpoint_freq=1024, shield="mlccst", progress=False, seed=3)


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


class SpeedCheck(BaseCallback):
    """Largest applied speed seen on the in-process shield wrappers, every step."""

    def __init__(self):
        super().__init__()
        self.max_speed = 0.0
        self.steps = 0

    def _on_step(self) -> bool:
        for sh in self.training_env.venv.shields():
            self.max_speed = max(self.max_speed,
                                 float(np.linalg.norm(sh.last_applied, axis=1).max()))
        self.steps += 1
        return True


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    check = SpeedCheck()
    res = train(SMOKE, out_dir=out, callbacks=[check])
    return out, res, check


# ---------------------------------------------------------------------------- adapter
@pytest.mark.parametrize("n_envs,num_cpus", [(1, 0), (3, 0), (2, 2)])
def test_adapter_shapes(n_envs, num_cpus):
    cfg = TrainConfig(num_robots=N, max_cycles=5, n_envs=n_envs, num_cpus=num_cpus)
    vec = make_vec_env(cfg)
    try:
        slots = N * n_envs
        assert vec.num_envs == slots and vec.num_robots == N and vec.n_envs == n_envs
        box = vec.action_space  # exactly [-1, 1]: what SB3's checker asks of an action Box
        assert np.all(box.low == -1) and np.all(box.high == 1) and box.shape == (2,)
        vec.seed(7)
        obs = vec.reset()
        assert obs.shape == (slots, OBS_DIM) and obs.dtype == np.float32
        for t in range(5):
            obs, rew, dones, infos = vec.step(np.full((slots, 2), 0.25, dtype=np.float32))
            assert obs.shape == (slots, OBS_DIM) and obs.dtype == np.float32
            assert rew.shape == (slots,) and rew.dtype == np.float32
            assert dones.shape == (slots,) and dones.dtype == bool
            assert len(infos) == slots and all("train" in i and "shield_status" in i
                                               for i in infos)
            assert dones.all() == (t == 4)
        for info in infos:  # the time limit is a truncation: SB3 bootstraps the value
            assert info["TimeLimit.truncated"] is True
            assert info["terminal_observation"].shape == (OBS_DIM,)
            assert info["train"]["applied"].shape == (2,)
            # the final step's figures survive SuperSuit's merge of the reset infos
            assert info["train"]["status"] == "optimal" and info["shield_status"] == -1
            np.testing.assert_allclose(info["train"]["applied_action"] * U_MAX,
                                       info["train"]["applied"])
    finally:
        vec.close()


def test_adapter_seeding_independent_of_process_layout():
    starts = []
    for num_cpus in (0, 2):
        vec = make_vec_env(TrainConfig(num_robots=N, max_cycles=5, n_envs=2, num_cpus=num_cpus))
        vec.seed(11)
        starts.append(vec.reset())
        vec.close()
    np.testing.assert_array_equal(starts[0], starts[1])
    assert not np.array_equal(starts[0][:N], starts[0][N:])  # copy k gets seed + k


# ---------------------------------------------------------------------------- smoke run
def test_smoke_training_writes_files(smoke):
    out, res, _ = smoke
    for name in ("final_model.zip", "train_summary.json", "learning_curve.png"):
        assert (out / name).is_file(), name
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "ppo_1024_steps.zip", "ppo_2048_steps.zip", "state_1024.json", "state_2048.json"]
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    s = json.loads((out / "train_summary.json").read_text())
    assert TrainConfig.from_dict(s["config"]) == SMOKE
    assert s["timesteps"] == 2048 and s["team_steps"] == 2048 // N
    assert s["wall_time_s"] > 0
    assert len(s["episodes"]) == 2048 // N // SMOKE.max_cycles
    assert all(e["length"] == SMOKE.max_cycles for e in s["episodes"])
    assert len(s["updates"]) == 2048 // (SMOKE.n_steps * N)
    for key in ("intervened_fraction", "fallbacks", "collisions", "disconnections"):
        assert key in s["shield"]
    assert sum(s["shield"]["status_counts"].values()) == s["team_steps"]
    assert set(s["shield"]["status_counts"]) <= {"optimal", "backtracked", "held"}


def test_smoke_training_is_safe(smoke):
    """--shield mlccst: no collision, no LOS disconnection, speed limit held, every step."""
    _, res, check = smoke
    s = res.summary["shield"]
    assert s["steps"] == 2048 // N
    assert s["collisions"] == 0 and s["disconnections"] == 0
    assert s["max_applied_speed"] <= U_MAX + 1e-9
    assert check.steps == 2048 // N and 0 < check.max_speed <= U_MAX + 1e-9
    w = res.summary["shield_wrappers"]  # the wrappers' own counts agree with the infos'
    for key in ("steps", "intervened", "fallbacks", "collisions", "disconnections"):
        assert w[key] == s[key], key


def test_saved_model_reloads_and_predicts(smoke):
    out, _, _ = smoke
    policy = TrainedPolicy(out / "final_model.zip")
    obs = np.zeros((N, OBS_DIM), dtype=np.float32)
    act, _ = policy.predict(obs)
    assert act.shape == (N, 2) and np.all(np.abs(act) <= 1) and policy.bound == 1.0
    one, _ = policy.predict(obs[0])
    assert one.shape == (2,)
    policy, env = load_trained(out)  # the README's three lines
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        actions, _ = policy.predict(obs)
        assert set(actions) == set(env.possible_agents)
        obs, rew, term, trunc, infos = env.step(actions)
    assert env.stats.steps == 3 and env.method == "mlccst"


def test_same_seed_same_first_update():
    cfg = SMOKE.replace(timesteps=512, n_steps=64, checkpoint_freq=0)
    a, b = (train(cfg).summary["updates"][0] for _ in range(2))
    assert a == b
    c = train(cfg.replace(seed=4)).summary["updates"][0]
    assert c["loss"] != a["loss"]


# ---------------------------------------------------------------------------- learn_from
class BufferCheck(BaseCallback):
    """Applied actions of each step, as the infos report them."""

    def __init__(self):
        super().__init__()
        self.applied = []

    def _on_step(self) -> bool:
        self.applied.append(np.stack([i["train"]["applied"] for i in self.locals["infos"]]))
        return True


@pytest.mark.parametrize("learn_from", ["applied", "nominal"])
def test_learn_from_sets_buffer_actions(learn_from):
    cfg = SMOKE.replace(timesteps=256, n_steps=64, checkpoint_freq=0, learn_from=learn_from,
                        log_std_init=0.0)  # wide samples: most get clipped or corrected
    check = BufferCheck()
    model = train(cfg, callbacks=[check]).model
    buf = model.rollout_buffer
    # (n_steps, slots, 2) -> SB3's flattened buffer order (slot-major after swap_and_flatten)
    applied = np.stack(check.applied).swapaxes(0, 1).reshape(-1, 2)
    if learn_from == "applied":  # the buffer holds env actions: the applied m/s over u_max
        np.testing.assert_allclose(buf.actions.reshape(-1, 2), applied / U_MAX, atol=1e-6)
        obs = th.as_tensor(buf.observations.reshape(-1, OBS_DIM))
        act = th.as_tensor(buf.actions.reshape(-1, 2))
        with th.no_grad():  # the policy has been updated since: recompute is not equal, but finite
            assert th.isfinite(model.policy.evaluate_actions(obs, act)[1]).all()
        assert np.isfinite(buf.log_probs).all()
    else:
        assert np.abs(buf.actions).max() > 1  # raw Gaussian samples, not the applied ones


class PenaltyCheck(BaseCallback):
    """The shields' penalty weights and the rewards' penalty part, per rollout."""

    def __init__(self):
        super().__init__()
        self.weights = []

    def _on_rollout_start(self) -> None:
        sh = self.training_env.venv.shields()
        self.weights.append((self.num_timesteps, sh[0].correction_penalty,
                             sh[0].intervention_penalty))

    def _on_step(self) -> bool:
        return True


def test_penalty_ramp_grows_both_weights_from_zero():
    cfg = SMOKE.replace(timesteps=1024, n_steps=32, checkpoint_freq=0, correction_penalty=2.0,
                        intervention_penalty=1.0, penalty_ramp=0.5)
    check = PenaltyCheck()
    train(cfg, callbacks=[check])
    t, c, b = (np.array(v) for v in zip(*check.weights, strict=True))
    np.testing.assert_allclose(b, np.minimum(t / 512, 1.0))
    np.testing.assert_allclose(c, 2.0 * b)
    assert b[0] == 0 and 0 < b[2] < 1 and b[-1] == 1.0  # 0, on the way, full
    with pytest.raises(ConfigError, match="penalty_ramp"):
        TrainConfig(penalty_ramp=1.5)
    with pytest.raises(ConfigError, match="in this process"):
        train(cfg.replace(n_envs=2, num_cpus=2, timesteps=256))


# ---------------------------------------------------------------------------- CLI / config
def test_eval_cli_compares_with_scripted(smoke, tmp_path, capsys):
    out, _, _ = smoke
    rc = train_py_main(["--eval", str(out / "final_model.zip"), "--eval-seeds", "5",
                        "--eval-steps", "12", "--no-animation", "--no-progress", "--out",
                        str(tmp_path)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "| 12 | final_task_distance |" in text and "learned - scripted [95 % CI]" in text
    res = json.loads((tmp_path / "eval_summary.json").read_text())
    assert {r["policy"] for r in res["per_seed"]} == {"trained", "scripted"}
    assert (tmp_path / "trained_seed5" / "summary.json").is_file()
    assert (tmp_path / "scripted_seed5" / "metrics.csv").is_file()
    assert res["stats"]["12"]["collision_steps"]["trained"] == 0


def test_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="learn_from"):
        TrainConfig(learn_from="both")
    with pytest.raises(ConfigError, match="shield"):
        TrainConfig(shield="cbf")
    with pytest.raises(ConfigError, match="unknown training config key"):
        TrainConfig.from_dict({"timesteps": 10, "lr": 1})
    with pytest.raises(ConfigError, match="unknown parameter"):
        TrainConfig(params={"r_com": 0.5})
    # a bad value is exit status 1 and the same through train.py and `mlccst train`
    assert train_py_main(["--timesteps", "0", "--no-progress"]) == 1
    assert mlccst_main(["train", "--timesteps", "0", "--no-progress"]) == 1


def test_scripted_return_reference():
    from mlccst_env.training.evaluate import scripted_return

    r = scripted_return(TrainConfig(num_robots=N, max_cycles=10), seeds=(0,))
    assert 0 < r <= 10  # progress reward is at most 1 per step
    assert r > 5  # the scripted policy moves at full speed: its m/s reach the env as such


def test_max_steps_is_a_deprecated_alias(tmp_path, capsys):
    with pytest.warns(DeprecationWarning, match="max_steps is deprecated"):
        assert TrainConfig(max_steps=64).max_cycles == 64
    old = SMOKE.to_dict()
    old["max_steps"] = old.pop("max_cycles")  # a 0.1 train_summary.json
    with pytest.warns(DeprecationWarning, match="max_steps is deprecated"):
        assert TrainConfig.from_dict(old) == SMOKE
    with pytest.raises(ConfigError, match="give only max_cycles"):
        TrainConfig.from_dict(dict(old, max_cycles=10))
    assert SMOKE.replace(seed=4).max_cycles == SMOKE.max_cycles
    rc = mlccst_main(["train", "--max-steps", "0", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 1 and "--max-steps is deprecated, use --max-cycles" in err
    assert "max_cycles must be an integer >= 1, got 0" in err
    assert mlccst_main(["train", "--max-cycles", "3", "--max-steps", "3"]) == 1


def test_log_std_init_is_half_the_speed_limit_in_unit_actions():
    import math

    assert math.exp(TrainConfig().log_std_init) == pytest.approx(0.5, abs=0.01)


def test_a_model_trained_on_v0_velocities_is_rescaled_to_unit_actions():
    from gymnasium import spaces

    class V0Model:  # what a 0.1 run saved: Box(-u_max, u_max)
        action_space = spaces.Box(-U_MAX, U_MAX, (2,), np.float32)

        def predict(self, obs, deterministic=True):
            return np.full((len(obs), 2), 0.1, dtype=np.float32), None

    policy = TrainedPolicy(V0Model())
    act, _ = policy.predict(np.zeros((3, OBS_DIM), dtype=np.float32))
    np.testing.assert_allclose(act, 0.5)  # 0.1 m/s = half the speed limit


def test_in_process_copies_step_exactly_as_supersuit():
    """The array backend (num_cpus 0) and SuperSuit's route give the same observations,
    rewards, dones and infos, through an auto-reset and the seeding of both copies."""
    from supersuit.vector import MakeCPUAsyncConstructor

    from mlccst_env.training.adapter import _CopyFactory
    from mlccst_env.training.vector import InProcessCopies

    cfg = TrainConfig(num_robots=8, n_envs=2, max_cycles=6, progress=False)
    fast = InProcessCopies([_CopyFactory(cfg, k).parallel for k in range(2)])
    slow = MakeCPUAsyncConstructor(0)([_CopyFactory(cfg, k) for k in range(2)],
                                      fast.observation_space, fast.action_space)
    opts = {"mlccst_train_seed": 3}
    o1, i1 = fast.reset(options=opts)
    o2, i2 = slow.reset(options=opts)
    np.testing.assert_array_equal(o1, o2)
    assert i1 == i2
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(14):  # two auto-resets of both copies
        a = rng.uniform(-1, 1, (16, 2)).astype(np.float32)
        r1, r2 = fast.step(a), slow.step(a)
        for x, y in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(x, y)
            assert x.dtype == y.dtype
        for x, y in zip(r1[4], r2[4], strict=True):
            assert x.keys() == y.keys()
            for key in x:
                if key in ("train", "terminal_observation"):
                    continue
                assert x[key] == y[key], key
            np.testing.assert_equal(x.get("terminal_observation"), y.get("terminal_observation"))
            assert x["train"]["status"] == y["train"]["status"]
            np.testing.assert_array_equal(x["train"]["applied"], y["train"]["applied"])
        dones += int(r1[3].all())
    assert dones == 2
    assert len(fast.shields()) == 2


# ---------------------------------------------------------------------------- shipped model
SHIPPED = Path(__file__).resolve().parents[1] / "models" / "ppo_mlccst_n8"


@pytest.mark.parametrize("n", [8, 16])
def test_shipped_policy_is_safe_and_moves_robots_to_their_targets(n):
    """models/ppo_mlccst_n8 (trained with the mlccst shield at N = 8) under the shield on a
    seed it never trained on, at its own team size and at twice it: no collision, no LOS
    disconnection, no fallback, and the team's task distance falls."""
    policy, env = load_trained(SHIPPED, num_robots=n)
    assert policy.env_options == TrainConfig.from_dict(
        json.loads((SHIPPED / "train_summary.json").read_text())["config"]
    ).env_options()
    drive_safely(env, policy)


def test_shipped_model_is_small_and_documented():
    files = {p.name for p in SHIPPED.iterdir()}
    assert {"final_model.zip", "train_summary.json", "README.md"} <= files
    shipped = [p for p in SHIPPED.rglob("*") if p.is_file()
               and not p.relative_to(SHIPPED).parts[0].startswith("eval")]  # eval/: gitignored
    assert sum(p.stat().st_size for p in shipped) < 2_000_000
    assert "python train.py" in (SHIPPED / "README.md").read_text()


def test_a_model_file_brings_its_runs_observation_and_a_mismatch_is_one_error(tmp_path):
    from mlccst_env.experiments import RolloutConfig, run_rollout
    from mlccst_env.training.ppo import TrainedPolicy as TP

    policy = TP(SHIPPED / "final_model.zip")  # read from train_summary.json beside it
    assert policy.env_options == {"held_edges": 3, "correction": True, "scripted": True}
    assert policy.residual
    cfg = RolloutConfig(num_robots=8, steps=5, animation=False)
    assert run_rollout(cfg, policy=policy, out_dir=None, progress=False).records
    with pytest.raises(ConfigError, match=r"observes \(68,\) but the env gives \(52,\)"):
        run_rollout(cfg, policy=TP(policy.model), out_dir=None, progress=False)
