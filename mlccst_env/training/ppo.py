"""PPO with one policy shared by all robots and the shield in the loop: :func:`train`.

Outputs under ``out_dir``:

=========================  ================================================================
``final_model.zip``        the trained SB3 PPO model
``checkpoints/``           ``ppo_<timesteps>_steps.zip`` every ``checkpoint_freq`` timesteps
``tb/``                    TensorBoard logs (SB3's ``rollout/``, ``train/``, plus ``shield/``
                           and ``episode/``)
``train_summary.json``     configuration, timesteps, wall time, throughput, episode-return
                           curve, PPO losses per update, shield statistics
``learning_curve.png``     episode return (robots' mean) against timesteps (needs matplotlib)
=========================  ================================================================

Load a trained policy with :func:`load_trained` (policy and the shielded env it was trained
in) or :class:`TrainedPolicy`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, InputError, require
from .adapter import make_parallel_env, make_vec_env
from .config import TrainConfig

__all__ = ["TrainResult", "TrainedPolicy", "load_summary", "load_trained", "train"]

SUMMARY = "train_summary.json"
FINAL_MODEL = "final_model.zip"


@dataclass
class TrainResult:
    """What :func:`train` produced: the model, the summary dict and the written files."""

    model: object
    summary: dict
    files: dict = field(default_factory=dict)


def _ppo_kwargs(config: TrainConfig, num_slots: int) -> dict:
    rollout = config.n_steps * num_slots
    arch = list(config.net_arch)
    return {
        "n_steps": config.n_steps,
        "batch_size": min(config.batch_size, rollout),
        "n_epochs": config.n_epochs,
        "learning_rate": config.learning_rate,
        "gamma": config.gamma,
        "gae_lambda": config.gae_lambda,
        "clip_range": config.clip_range,
        "ent_coef": config.ent_coef,
        "vf_coef": config.vf_coef,
        "max_grad_norm": config.max_grad_norm,
        "policy_kwargs": {"log_std_init": config.log_std_init,
                          "net_arch": {"pi": arch, "vf": arch}},
    }


def train(config: TrainConfig, out_dir: str | Path | None = None,
          callbacks: list | None = None) -> TrainResult:
    """Train PPO under ``config``; write the files of the module docstring to ``out_dir``.

    :param out_dir: output directory; ``None`` writes nothing (the model stays in memory).
    :param callbacks: extra SB3 callbacks, run after the package's own (their
        ``self.training_env.venv`` is the :class:`~mlccst_env.training.adapter.SharedPolicyVecEnv`).
    """
    sb3 = require("stable_baselines3", "train")
    th = require("torch", "train")
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import VecMonitor

    from .callbacks import LearnFromApplied, PenaltyRamp, ProgressBar, TrainingRecorder

    th.set_num_threads(config.torch_threads)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    vec = make_vec_env(config)
    env = VecMonitor(vec)
    model = sb3.PPO("MlpPolicy", env, seed=config.seed, device="cpu", verbose=0,
                    tensorboard_log=str(out / "tb") if out is not None else None,
                    **_ppo_kwargs(config, vec.num_envs))
    recorder = TrainingRecorder(vec.num_robots, vec.n_envs)
    extra = list(callbacks or [])
    callbacks = [recorder]
    if config.learn_from == "applied":
        callbacks.insert(0, LearnFromApplied())
    if config.penalty_ramp:
        shields = vec.shields()
        if shields is None:
            env.close()
            raise ConfigError("penalty_ramp needs the env copies in this process "
                              "(num_cpus 0 or 1): it sets the shields' penalty weights")
        callbacks.append(PenaltyRamp(shields, config.correction_penalty,
                                     config.intervention_penalty,
                                     int(config.penalty_ramp * config.timesteps)))
    if out is not None and config.checkpoint_freq:
        callbacks.append(CheckpointCallback(
            save_freq=max(config.checkpoint_freq // vec.num_envs, 1),
            save_path=str(out / "checkpoints"), name_prefix="ppo"))
    if config.progress:
        callbacks.append(ProgressBar(config.timesteps, recorder))
    callbacks += extra
    t0 = time.perf_counter()
    try:
        model.learn(total_timesteps=config.timesteps, callback=CallbackList(callbacks),
                    tb_log_name="ppo", progress_bar=False)
        wall = time.perf_counter() - t0
        wrapper_stats = _wrapper_stats(vec)
    finally:
        env.close()
    summary = {
        "config": config.to_dict(),
        "timesteps": int(model.num_timesteps),
        "team_steps": int(recorder.shield["steps"]),
        "wall_time_s": wall,
        "timesteps_per_s": model.num_timesteps / wall if wall > 0 else None,
        "num_slots": vec.num_envs,
        "episodes": recorder.episodes,
        "updates": recorder.updates,
        "shield": recorder.shield_summary(),
        "shield_wrappers": wrapper_stats,
        "versions": _versions(),
    }
    files = {}
    if out is not None:
        files["model"] = out / FINAL_MODEL
        model.save(str(files["model"]))
        files["summary"] = out / SUMMARY
        files["summary"].write_text(json.dumps(summary, indent=1, default=_json_default))
        if out is not None and config.checkpoint_freq:
            files["checkpoints"] = out / "checkpoints"
        files["tensorboard"] = out / "tb"
        try:
            from .plotting import plot_learning_curves

            files["learning_curve"] = plot_learning_curves(
                {f"shield={config.shield}": summary}, out / "learning_curve.png")
        except ImportError:  # matplotlib is the viz extra; the run itself succeeded
            pass
    return TrainResult(model=model, summary=summary, files=files)


def _wrapper_stats(vec) -> dict | None:
    """Summed ShieldStats of in-process copies (a cross-check of the callback's counts)."""
    shields = vec.shields()
    if shields is None:
        return None
    total: dict = {}
    for sh in shields:
        for key, v in sh.stats.as_dict().items():
            if isinstance(v, dict):
                d = total.setdefault(key, {})
                for s, c in v.items():
                    d[s] = d.get(s, 0) + c
            elif key not in ("intervened_fraction", "mean_filter_ms"):
                total[key] = total.get(key, 0) + v
    steps = max(total.get("steps", 0), 1)
    total["intervened_fraction"] = total.get("intervened", 0) / steps
    total["mean_filter_ms"] = 1e3 * total.get("time_total", 0.0) / steps
    return total


def _versions() -> dict:
    import importlib.metadata as md

    out: dict[str, str | None] = {}
    for pkg in ("stable_baselines3", "torch", "supersuit", "pettingzoo", "gymnasium"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:  # pragma: no cover
            out[pkg] = None
    return out


def _json_default(o):
    if isinstance(o, (np.integer, np.floating, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# ---------------------------------------------------------------------------- loading
def run_dir_of(model_path: Path) -> Path:
    """The run directory of a model (``final_model.zip`` or ``checkpoints/ppo_*.zip``)."""
    for d in (model_path.parent, model_path.parent.parent):
        if (d / SUMMARY).is_file():
            return d
    raise InputError(f"no {SUMMARY} next to {model_path} or one directory up; "
                     f"pass the run directory written by train.py")


def load_summary(path: str | Path) -> dict:
    """``train_summary.json`` of a run directory or of a model file inside it."""
    p = Path(path)
    run = p if p.is_dir() else run_dir_of(p)
    return json.loads((run / SUMMARY).read_text())


def _run_observation_options(model_path: Path) -> dict:
    """The observation options of the run a saved model belongs to ({} outside a run dir)."""
    try:
        summary = load_summary(model_path)
    except (InputError, OSError, ValueError):
        return {}
    return TrainConfig.from_dict(summary["config"]).observation_options()


class TrainedPolicy:
    """A trained PPO model with the package's policy call shape (like the scripted policies).

    ``predict(observation, state=None, episode_start=None, deterministic=True)`` takes one
    robot's observation (obs_dim,), a batch (B, obs_dim) or a dict {agent: obs} and returns
    ``(action, state)``: env actions of ``los_coordination_v1`` (in [-1, 1], times u_max m/s),
    clipped to the action box (a dict for a dict input). A model trained on v0's m/s box
    ``[-u_max, u_max]`` is rescaled to that box (its output divided by u_max), so old runs
    still evaluate.

    :param model: an SB3 model, or the path of a saved one.
    :param env_options: the env's observation options the model was trained with (e.g.
        ``{"held_edges": 3}``; :meth:`TrainConfig.observation_options`).
        :func:`~mlccst_env.experiments.run_rollout` builds its env with them. Default: read
        from the ``train_summary.json`` of the run the model file belongs to (none: ``{}``).
    """

    def __init__(self, model, env_options: dict | None = None):
        if isinstance(model, (str, Path)):
            sb3 = require("stable_baselines3", "train")
            path = Path(model)
            if not path.exists() and not path.with_suffix(".zip").exists():
                raise InputError(f"no saved model at {path}")
            if env_options is None:
                env_options = _run_observation_options(path)
            model = sb3.PPO.load(str(path), device="cpu")
        self.env_options = dict(env_options or {})
        self.model = model
        high = np.asarray(getattr(model.action_space, "high", 1.0), dtype=float)
        low = np.asarray(getattr(model.action_space, "low", -1.0), dtype=float)
        if not (np.allclose(high, -low) and np.all(high > 0)):
            raise ConfigError(f"the model's action space {model.action_space} is not a "
                              f"symmetric box; not a policy of this package")
        #: the model's action bound: 1 (v1), u_max (a model trained on v0's m/s box)
        self.bound = float(np.max(high))

    def _unit(self, act):
        return act if self.bound == 1.0 else np.asarray(act, dtype=np.float32) / self.bound

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if isinstance(observation, dict):
            keys = list(observation)
            batch = np.stack([np.asarray(observation[a], dtype=np.float32) for a in keys])
            act, _ = self.model.predict(batch, deterministic=deterministic)
            act = self._unit(act)
            return {a: act[i] for i, a in enumerate(keys)}, state
        act, _ = self.model.predict(np.asarray(observation, dtype=np.float32),
                                    deterministic=deterministic)
        return self._unit(act), state


def load_trained(path: str | Path, shield: str | None = None, render_mode: str | None = None,
                 num_robots: int | None = None):
    """``(policy, env)``: a :class:`TrainedPolicy` and a fresh shielded env like its training env.

    :param path: run directory (uses ``final_model.zip``) or a model file inside it.
    :param shield: override the shield method (default: the one it was trained with).
    :param num_robots: another team size (the shared policy's observation does not depend on N).
    """
    p = Path(path)
    model_path = p / FINAL_MODEL if p.is_dir() else p
    config = TrainConfig.from_dict(load_summary(p)["config"])
    if shield is not None:
        config = config.replace(shield=shield)
    if num_robots is not None:
        config = config.replace(num_robots=num_robots)
    if not model_path.exists():
        raise InputError(f"no saved model at {model_path}")
    env = make_parallel_env(config, render_mode=render_mode).shield
    return TrainedPolicy(model_path, env_options=config.observation_options()), env

