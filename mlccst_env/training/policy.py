"""A trained policy and the run it came from: :class:`TrainedPolicy`, :func:`load_trained`,
:func:`load_summary`, :func:`run_dir_of`, and :class:`ExportedPolicy` (a network exported as
plain torch).

A run directory (written by :func:`mlccst_env.training.train`) holds ``final_model.zip``
(the SB3 backend) or ``policy.json`` + ``policy.pt`` (the exported network of the RLlib
backend), ``train_summary.json`` (whose ``config`` rebuilds the env: :class:`TrainConfig`),
checkpoints and logs; a model file inside it (``final_model.zip``, ``checkpoints/ppo_*.zip``,
``policy.json``) finds its run one or two levels up.

The exported format (:data:`EXPORT_SPEC`, read without ray, with torch only)::

    {"format": "mlccst_env.mlp_policy", "version": 1, "obs_dim": 54, "hidden_sizes": [64, 64],
     "activation": "tanh", "action_dim": 2, "action_low": -1.0, "action_high": 1.0,
     "modules": {"shared": "policy.pt"}, "route": null, ...}

Each module file is a ``torch.save`` state dict of ``nn.Sequential(Linear, act, ..., Linear)``
(keys ``"0.weight"``, ``"0.bias"``, ...) plus ``"log_std"`` (action_dim,): the Gaussian
policy's mean network and its state-independent log standard deviation. With one module per
subgroup, ``route`` is ``{"by": "subgroup", "slice": [start, stop], "modules": [...]}``: each
observation goes to the module of its subgroup one-hot ``obs[start:stop]``.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..errors import ConfigError, InputError, interrupt_of, reason, require
from ..experiments.records import read_json
from .config import TrainConfig
from .residual import compose, scripted_of

__all__ = ["EXPORT_FORMAT", "EXPORT_SPEC", "EXPORT_WEIGHTS", "FINAL_MODEL", "SUMMARY",
           "ExportedPolicy", "TrainedPolicy", "load_summary", "load_trained", "model_file",
           "run_dir_of"]

SUMMARY = "train_summary.json"
FINAL_MODEL = "final_model.zip"
#: an exported network's architecture (JSON) and, for a single module, its weights
EXPORT_SPEC = "policy.json"
EXPORT_WEIGHTS = "policy.pt"
EXPORT_FORMAT = "mlccst_env.mlp_policy"
#: activations an exported network may use (names of ``torch.nn`` modules)
_ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "silu": "SiLU", "swish": "SiLU",
                "linear": "Identity"}


def run_dir_of(model_path: str | Path) -> Path:
    """The run directory of a model (``final_model.zip``, ``checkpoints/ppo_*.zip`` or
    ``policy.json``)."""
    model_path = Path(model_path)
    for d in (model_path.parent, model_path.parent.parent):
        if (d / SUMMARY).is_file():
            return d
    raise InputError(f"no {SUMMARY} next to {model_path} or one directory up; "
                     f"pass the run directory written by mlccst train")


def model_file(path: str | Path) -> Path:
    """The model a run directory or model path names: ``final_model.zip`` (SB3 backend) or
    ``policy.json`` (an exported network: RLlib backend). ``RUN/final_model.zip`` of a run
    that has none but an exported network, and ``policy.pt``, name that ``policy.json``."""
    p = Path(path)
    if p.is_dir():
        p = p / FINAL_MODEL
    exported = p.with_name(EXPORT_SPEC)
    if p.name == EXPORT_WEIGHTS or (p.name == FINAL_MODEL and not p.exists()
                                    and exported.is_file()):
        return exported
    return p


def load_summary(path: str | Path) -> dict:
    """``train_summary.json`` of a run directory or of a model file inside it."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p} does not exist: pass a run directory written by mlccst train "
                         f"or a model file inside one")
    run = p if p.is_dir() else run_dir_of(p)
    if not (run / SUMMARY).is_file():
        raise InputError(f"{run} is not a training run directory (no {SUMMARY})")
    summary = read_json(run / SUMMARY, "training summary")
    if not isinstance(summary, dict) or not isinstance(summary.get("config"), dict):
        raise InputError(f"{run / SUMMARY} has no 'config' (an object): not written by "
                         f"mlccst train, or damaged")
    return summary


def _run_config(model_path: Path) -> TrainConfig | None:
    """The configuration of the run a saved model belongs to (``None`` outside a run)."""
    try:
        return TrainConfig.from_dict(load_summary(model_path)["config"])
    except (InputError, ConfigError, KeyError):
        return None


class ExportedPolicy:
    """A Gaussian MLP policy exported as plain torch (module docstring), with the predict
    shape of an SB3 model: ``predict(obs, deterministic=True) -> (actions, None)``, actions
    clipped to ``[action_low, action_high]``; the deterministic action is the Gaussian mean.
    Needs torch, not ray; what :class:`TrainedPolicy` loads for an RLlib run.

    :param path: the ``policy.json`` (or its directory).
    :param seed: seed of the noise of ``deterministic=False``.
    """

    def __init__(self, path: str | Path, seed: int | None = None):
        th = require("torch", "train")
        import gymnasium as gym

        p = Path(path)
        p = p / EXPORT_SPEC if p.is_dir() else p
        spec = read_json(p, "exported policy")
        if not isinstance(spec, dict):
            raise InputError(f"{p} is not an exported policy (a JSON {type(spec).__name__}, "
                             f"not an object)")
        if spec.get("format") != EXPORT_FORMAT:
            raise InputError(f"{p} is not an exported policy (format {spec.get('format')!r}, "
                             f"expected {EXPORT_FORMAT!r})")
        try:
            self.obs_dim, self.action_dim = int(spec["obs_dim"]), int(spec["action_dim"])
            if isinstance(spec["hidden_sizes"], str):  # "64" would read as (6, 4)
                raise TypeError("hidden_sizes must be a list of layer sizes")
            self.hidden_sizes = [int(h) for h in spec["hidden_sizes"]]
            activation = _ACTIVATIONS[str(spec["activation"])]
            files = dict(spec["modules"])
            route = spec.get("route")
            self.route = None if route is None else (slice(*route["slice"]),
                                                     list(route["modules"]))
            low = float(spec.get("action_low", -1.0))
            high = float(spec.get("action_high", 1.0))
            if not low < high:
                raise ValueError(f"action_low {low} must be below action_high {high}")
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{p}: malformed exported policy ({exc!r})") from None
        self.spec = spec
        self.torch = th
        self.nets: dict = {}
        self.log_std: dict = {}
        for name, file in files.items():
            sizes = [self.obs_dim, *self.hidden_sizes, self.action_dim]
            layers: list = []
            for k in range(len(sizes) - 1):
                layers.append(th.nn.Linear(sizes[k], sizes[k + 1]))
                if k < len(sizes) - 2:
                    layers.append(getattr(th.nn, activation)())
            net = th.nn.Sequential(*layers)
            weights = p.parent / str(file)
            try:
                state = th.load(weights, map_location="cpu", weights_only=True)
                self.log_std[name] = np.asarray(state.pop("log_std"), dtype=np.float32)
                net.load_state_dict(state)
            except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
                if interrupt_of(exc) is not None:
                    raise
                raise InputError(f"{weights} is not the weights {p.name} describes "
                                 f"({type(exc).__name__}: {reason(exc)}); export the run again, "
                                 f"or check it with verify_run") from None
            self.nets[name] = net.eval()
        if self.route is None and len(self.nets) != 1:
            raise InputError(f"{p}: {len(self.nets)} modules and no route")
        if self.route is not None and not set(self.route[1]) <= set(self.nets):
            raise InputError(f"{p}: its route names modules {self.route[1]}, but it has "
                             f"{sorted(self.nets)}")
        self.action_space = gym.spaces.Box(np.full(self.action_dim, low, dtype=np.float32),
                                           np.full(self.action_dim, high, dtype=np.float32),
                                           dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.obs_dim,),
                                                dtype=np.float32)
        self._rng = np.random.default_rng(seed)

    def _modules(self, obs: np.ndarray) -> list[str]:
        """The module of each observation row (its subgroup's, with a route)."""
        if self.route is None:
            return [next(iter(self.nets))] * len(obs)
        sl, names = self.route
        return [names[int(g)] for g in np.argmax(obs[:, sl], axis=1)]

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim == 0 or obs.shape[-1] != self.obs_dim:
            raise InputError(f"observation must have shape ({self.obs_dim},) or (B, "
                             f"{self.obs_dim}), got {obs.shape}")
        batch = obs.reshape(-1, self.obs_dim)
        mean = np.empty((len(batch), self.action_dim), dtype=np.float32)
        std = np.empty_like(mean)
        names = np.asarray(self._modules(batch))
        with self.torch.no_grad():
            for name in dict.fromkeys(names.tolist()):
                rows = names == name
                mean[rows] = self.nets[name](self.torch.as_tensor(batch[rows])).numpy()
                std[rows] = np.exp(self.log_std[name])
        act = mean if deterministic else mean + std * self._rng.standard_normal(
            mean.shape).astype(np.float32)
        act = np.clip(act, self.action_space.low, self.action_space.high)
        return (act[0] if obs.ndim == 1 else act.reshape(*obs.shape[:-1], -1)), state


def _load_model(path: Path):
    """An exported network (``policy.json``) or a saved SB3 model."""
    if path.suffix == ".json":
        return ExportedPolicy(path)
    sb3 = require("stable_baselines3", "train")
    if not path.is_file():
        raise InputError(f"no saved model at {path}")
    try:
        return sb3.PPO.load(str(path), device="cpu")
    except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile, RuntimeError) as exc:
        raise InputError(f"{path} is not a saved stable-baselines3 PPO model (mlccst train "
                         f"writes final_model.zip): {reason(exc)}") from None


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

    :param model: an SB3 model or an :class:`ExportedPolicy`, or the path of a saved one
        (``final_model.zip``, ``policy.json``, or a run directory: :func:`model_file`).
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
            path = model_file(model)
            if not path.exists() and not path.with_suffix(".zip").exists():
                raise InputError(f"no saved model at {path}")
            config = _run_config(path)
            model = _load_model(path)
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

    :param path: run directory (uses ``final_model.zip``, or the exported ``policy.json`` of
        an RLlib run) or a model file inside it.
    :param shield: override the shield method (default: the one it was trained with).
    :param num_robots: another team size (the shared policy's observation does not depend on N).
    """
    from .adapter import make_parallel_env

    p = Path(path)
    model_path = model_file(p)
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
