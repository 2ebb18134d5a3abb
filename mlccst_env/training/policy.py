"""A trained policy and the run it came from: :class:`TrainedPolicy`, :func:`load_trained`,
:func:`load_summary`, :func:`run_dir_of`.

A run directory (written by :func:`mlccst_env.training.train`) holds ``final_model.zip``,
``train_summary.json`` (whose ``config`` rebuilds the env: :class:`TrainConfig`), checkpoints
and logs; a model file inside it (``final_model.zip``, ``checkpoints/ppo_*.zip``) finds its
run one or two levels up.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ConfigError, InputError, require
from ..experiments.records import read_json
from .config import TrainConfig
from .residual import compose, scripted_of

__all__ = ["FINAL_MODEL", "SUMMARY", "TrainedPolicy", "load_summary", "load_trained",
           "run_dir_of"]

SUMMARY = "train_summary.json"
FINAL_MODEL = "final_model.zip"


def run_dir_of(model_path: str | Path) -> Path:
    """The run directory of a model (``final_model.zip`` or ``checkpoints/ppo_*.zip``)."""
    model_path = Path(model_path)
    for d in (model_path.parent, model_path.parent.parent):
        if (d / SUMMARY).is_file():
            return d
    raise InputError(f"no {SUMMARY} next to {model_path} or one directory up; "
                     f"pass the run directory written by mlccst train")


def load_summary(path: str | Path) -> dict:
    """``train_summary.json`` of a run directory or of a model file inside it."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p} does not exist: pass a run directory written by mlccst train "
                         f"or a model file inside one")
    run = p if p.is_dir() else run_dir_of(p)
    if not (run / SUMMARY).is_file():
        raise InputError(f"{run} is not a training run directory (no {SUMMARY})")
    return read_json(run / SUMMARY, "training summary")


def _run_config(model_path: Path) -> TrainConfig | None:
    """The configuration of the run a saved model belongs to (``None`` outside a run)."""
    try:
        return TrainConfig.from_dict(load_summary(model_path)["config"])
    except (InputError, ConfigError, KeyError):
        return None


class TrainedPolicy:
    """A trained PPO model with the package's policy call shape (like the scripted policies).

    ``predict(observation, state=None, episode_start=None, deterministic=True)`` takes one
    robot's observation (obs_dim,), a batch (B, obs_dim) or a dict {agent: obs} and returns
    ``(action, state)``: env actions of ``los_coordination_v2`` (in [-1, 1], times u_max m/s),
    clipped to the action box (a dict for a dict input). A residual policy's action is its
    model's output plus the scripted command the observation carries
    (:func:`~mlccst_env.training.residual.compose`). A model trained on v0's m/s box
    ``[-u_max, u_max]`` is rescaled to that box (its output divided by u_max), so old runs
    still evaluate.

    :param model: an SB3 model, or the path of a saved one.
    :param env_options: the env options the model was trained with (e.g. ``{"held_edges":
        3}``; :meth:`TrainConfig.env_options`). :func:`~mlccst_env.experiments.run_rollout`
        builds its env with them. Default: read from the ``train_summary.json`` of the run the
        model file belongs to (none: ``{}``).
    :param residual: whether the model outputs residuals (default: from the run, else
        ``False``); needs ``scripted=True`` among the env options.
    """

    def __init__(self, model, env_options: dict | None = None, residual: bool | None = None):
        config = None
        if isinstance(model, (str, Path)):
            sb3 = require("stable_baselines3", "train")
            path = Path(model)
            if not path.exists() and not path.with_suffix(".zip").exists():
                raise InputError(f"no saved model at {path}")
            config = _run_config(path)
            model = sb3.PPO.load(str(path), device="cpu")
        if env_options is None:
            env_options = config.env_options() if config is not None else {}
        if residual is None:
            residual = bool(config.residual) if config is not None else False
        self.env_options = dict(env_options)
        self.residual = bool(residual)
        if self.residual and not self.env_options.get("scripted"):
            raise ConfigError("a residual policy needs the scripted command in its "
                              "observation: env_options must have scripted=True")
        self.model = model
        high = np.asarray(getattr(model.action_space, "high", 1.0), dtype=float)
        low = np.asarray(getattr(model.action_space, "low", -1.0), dtype=float)
        if not (np.allclose(high, -low) and np.all(high > 0)):
            raise ConfigError(f"the model's action space {model.action_space} is not a "
                              f"symmetric box; not a policy of this package")
        #: the model's action bound: 1 (v1), u_max (a model trained on v0's m/s box)
        self.bound = float(np.max(high))

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        act, _ = self.model.predict(obs, deterministic=deterministic)
        if self.bound != 1.0:
            act = np.asarray(act, dtype=np.float32) / self.bound
        return compose(act, scripted_of(obs)) if self.residual else act

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        if isinstance(observation, dict):
            keys = list(observation)
            batch = np.stack([np.asarray(observation[a], dtype=np.float32) for a in keys])
            act = self._act(batch, deterministic)
            return {a: act[i] for i, a in enumerate(keys)}, state
        return self._act(np.asarray(observation, dtype=np.float32), deterministic), state


def load_trained(path: str | Path, shield: str | None = None, render_mode: str | None = None,
                 num_robots: int | None = None):
    """``(policy, env)``: a :class:`TrainedPolicy` and a fresh shielded env like its training env.

    :param path: run directory (uses ``final_model.zip``) or a model file inside it.
    :param shield: override the shield method (default: the one it was trained with).
    :param num_robots: another team size (the shared policy's observation does not depend on N).
    """
    from .adapter import make_parallel_env

    p = Path(path)
    model_path = p / FINAL_MODEL if p.is_dir() else p
    config = TrainConfig.from_dict(load_summary(p)["config"])
    if shield is not None:
        config = config.replace(shield=shield)
    if num_robots is not None:
        config = config.replace(num_robots=num_robots, mixed_sizes=())
    if not model_path.exists():
        raise InputError(f"no saved model at {model_path}")
    env = make_parallel_env(config, render_mode=render_mode).shield
    return TrainedPolicy(model_path, env_options=config.env_options(),
                         residual=config.residual), env
