"""MAPPO and IPPO on the batched TorchRL env (``TrainConfig.backend="torchrl"``, ``mlccst
train --backend torchrl``): the same configuration, run directory, summary, checkpoints and
exported policy as the SB3 and RLlib backends, from TorchRL's own pieces.

:func:`mlccst_env.training.train` calls :func:`learn` for such a config. Nothing here is a
hand-written PPO: the loss is TorchRL's :class:`~torchrl.objectives.multiagent.MAPPOLoss` /
:class:`~torchrl.objectives.multiagent.IPPOLoss` (both :class:`~torchrl.objectives.ClipPPOLoss`
with TorchRL's multi-agent GAE), the networks are :class:`~torchrl.modules.MultiAgentMLP`,
the value normalisation is :class:`~torchrl.modules.value_norm.PopArtValueNorm`, the
samples come from a :class:`~torchrl.collectors.Collector` and the minibatches from
a :class:`~torchrl.data.ReplayBuffer` without replacement (the TorchRL multi-agent PPO
tutorial's loop).

**Env.** One :class:`mlccst_env.torchrl.LOSCoordinationEnv` of ``n_envs`` copies (its batch
size B), group ``"robot"`` of N, ``return_state=True``; the run's env options, reward terms
and shield knobs as :meth:`TrainConfig.env_kwargs` / :meth:`TrainConfig.shield_kwargs` give
them to the other backends. Copy b starts from ``seed + b`` (``set_seed``); a resumed run
from ``seed + timesteps``. ``episode_lengths`` are drawn per copy and episode by
:class:`DrawnEpisodeLengths`, a TorchRL transform that truncates the copy (the env itself
runs with ``max_cycles`` = the longest drawn length).

**Actor.** One network shared by all robots (``MultiAgentMLP(centralized=False,
share_params=True)``, ``net_arch``, tanh) giving the mean of a diagonal Gaussian with a
state-independent log std (``AddStateIndependentNormalScale``, from ``log_std_init``), SB3's
initialisation (orthogonal, gain sqrt 2, 0.01 for the mean layer). With ``residual`` the
mean is the network's output plus the scripted command the observation carries (the last
two entries), and the mean layer starts at zero: the sampled action is the residual
policy's sample, composed as :func:`~.residual.compose` does (the env clips to the box).

**Critic.** ``critic="mappo"``: each robot's value is ``MultiAgentMLP(centralized=False,
share_params=True)`` of its own observation concatenated with the env's global
``state`` (every robot's position, target offset and waypoint offset): the critic is
centralised on the state, as an agent-specific global state (Yu et al. 2022, their best
variant), so it gives each robot its own value under per-robot rewards. ``critic="ippo"``:
of the own observation only. Both from the same code, the only difference being the critic's
inputs.

**PPO settings** (TrainConfig, SB3's names): one rollout is ``n_steps`` steps of the B
copies (``n_steps * N * B`` robot-steps, as SB3's ``n_steps * slots``); ``batch_size``
robot-steps per minibatch (``batch_size // N`` team steps, each with all its robots, which
the centralised critic needs), ``n_epochs`` passes; ``gamma``, ``gae_lambda``,
``clip_range``, ``ent_coef``, ``vf_coef`` (critic coefficient), ``max_grad_norm``,
``learning_rate`` (Adam, eps 1e-5 as SB3). Advantages standardised per minibatch over all
robots (as SB3). A time limit is a truncation: GAE bootstraps the value of the true last
observation (the collector keeps it under ``"next"`` before the copy is reset).
``cost_limit``: the PID Lagrange multiplier of the SB3 backend, applied to the rollout's
rewards (``-lambda`` per robot-step the shield corrected, ``shield_corrected``) before GAE.

**Outputs** (the run directory of :mod:`.rundir`): ``policy.json`` + ``policy.pt`` (the
actor exported as plain torch, :class:`~.policy.ExportedPolicy`, so ``mlccst eval`` and
:func:`~.policy.load_trained` read it unchanged), ``torchrl_model.pt`` (actor, critic and
value normaliser state dicts), ``checkpoints/torchrl_<t>_steps.pt`` + ``state_<t>.json``,
``tb/`` (TensorBoard when installed), ``train_summary.json`` (the other backends' keys plus
``torchrl``) and ``learning_curve.png``.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from pathlib import Path

import numpy as np

from ..errors import require
from ..experiments.records import read_json, write_json
from .checkpoints import latest_checkpoint
from .config import TrainConfig

__all__ = ["FINAL_CHECKPOINT", "DrawnEpisodeLengths", "build_loss", "build_modules",
           "export_checkpoint", "export_weights", "learn", "load_networks", "make_env"]

#: the finished run's networks (state dicts), beside the exported policy
FINAL_CHECKPOINT = "torchrl_model.pt"
GROUP = "robot"
_FLAGS = ("intervened", "fallbacks", "collisions", "disconnections")


def _transform_base():
    return require("torchrl.envs", "torchrl").Transform


class DrawnEpisodeLengths(_transform_base()):  # type: ignore[misc]
    """Truncate each copy of a batched env after a length drawn from ``[lo, hi]`` per episode.

    The draw of copy k uses a generator seeded with ``[seed + k, 0x1E]`` (the SB3 backend's
    :class:`~.adapter.StepRecorder` seeds its draws the same way). At the drawn step the
    copy's root and group ``done`` / ``truncated`` are set, so the collector resets it.
    """

    def __init__(self, num_envs: int, lo: int, hi: int, seed: int, group: str = GROUP):
        import torch

        super().__init__(in_keys=[], out_keys=[])
        self.lo, self.hi, self.group = int(lo), int(hi), group
        self.rngs = [np.random.default_rng([int(seed) + k, 0x1E]) for k in range(num_envs)]
        self.count = torch.zeros(num_envs, dtype=torch.long)
        self.limit = torch.full((num_envs,), self.hi, dtype=torch.long)

    def _draw(self, copies) -> None:
        for k in copies:
            self.count[k] = 0
            self.limit[k] = int(self.rngs[k].integers(self.lo, self.hi + 1))

    def _reset(self, tensordict, tensordict_reset):
        n = len(self.rngs)
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(n, -1).any(-1).cpu().numpy()
        self._draw(range(n) if mask is None else np.flatnonzero(mask))
        return tensordict_reset

    def _step(self, tensordict, next_tensordict):
        self.count += 1
        trunc = self.count >= self.limit
        if bool(trunc.any()):
            for key in ("done", "truncated"):
                root = next_tensordict.get(key)
                next_tensordict.set(key, root | trunc.reshape(root.shape))
                per = next_tensordict.get((self.group, key))
                next_tensordict.set((self.group, key),
                                    per | trunc[:, None, None].expand(per.shape))
        return next_tensordict


def make_env(config: TrainConfig, seed: int):
    """The batched training env of ``config`` (module docstring), seeded with ``seed``."""
    from ..torchrl import LOSCoordinationEnv

    kwargs = config.env_kwargs()
    lengths = config.episode_lengths
    if lengths:
        kwargs["max_cycles"] = max(int(lengths[1]), 1)
    num_robots = kwargs.pop("num_robots")
    knobs = dict(config.shield_kwargs(), correction_penalty=config.correction_penalty,
                 intervention_penalty=config.intervention_penalty)
    env = LOSCoordinationEnv(num_envs=config.n_envs, num_robots=num_robots,
                             shield=config.shield, group_map=GROUP, return_state=True,
                             shield_params=knobs, **kwargs)
    if lengths:
        from torchrl.envs import TransformedEnv

        env = TransformedEnv(env, DrawnEpisodeLengths(config.n_envs, lengths[0], lengths[1],
                                                      seed))
    env.set_seed(int(seed))
    return env


def _modules_classes():
    """The two small ``nn.Module`` classes of the networks (defined once torch is imported)."""
    import torch

    class ResidualMean(torch.nn.Module):
        """The actor's mean: the shared MLP's output, plus the observation's scripted
        command (its last two entries) for a residual policy."""

        def __init__(self, mlp, residual: bool):
            super().__init__()
            self.mlp, self.residual = mlp, bool(residual)

        def forward(self, obs):
            out = self.mlp(obs)
            return out + obs[..., -2:] if self.residual else out

    class AgentState(torch.nn.Module):
        """Each robot's critic input: its observation and the env's global state."""

        def forward(self, obs, state):
            return torch.cat([obs, state.unsqueeze(-2).expand(*obs.shape[:-1], -1)], -1)

    return ResidualMean, AgentState


def _init_mlp(mlp, last_gain: float, zero_last: bool = False) -> None:
    """SB3's initialisation of a MultiAgentMLP, in place (its stateful view shares the
    parameters, TorchRL's recipe): orthogonal weights (gain sqrt 2, ``last_gain`` for the
    output layer; zero with ``zero_last``), zero biases."""
    import torch

    net = mlp.get_stateful_net(copy=True)
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for k, layer in enumerate(linears):
            last = k == len(linears) - 1
            torch.nn.init.orthogonal_(layer.weight, gain=last_gain if last else math.sqrt(2))
            torch.nn.init.zeros_(layer.bias)
            if last and zero_last:
                layer.weight.zero_()


def build_modules(config: TrainConfig, obs_dim: int, state_dim: int, num_robots: int):
    """``(actor, critic, actor_mlp, scale)``: the ProbabilisticActor, the critic
    TensorDictModule, the actor's MultiAgentMLP and its AddStateIndependentNormalScale (the
    last two are what :func:`export_weights` exports)."""
    import torch
    from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
    from tensordict.nn import TensorDictSequential as Seq
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor
    from torchrl.modules.distributions import IndependentNormal

    ResidualMean, AgentState = _modules_classes()
    arch = list(config.net_arch)
    actor_mlp = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2, n_agents=num_robots,
                              centralized=False, share_params=True, depth=len(arch),
                              num_cells=arch, activation_class=torch.nn.Tanh)
    _init_mlp(actor_mlp, 0.01, zero_last=config.residual)
    scale = AddStateIndependentNormalScale(2, scale_mapping="exp",
                                           init_value=float(config.log_std_init))
    mean = TensorDictModule(torch.nn.Sequential(ResidualMean(actor_mlp, config.residual), scale),
                            in_keys=[(GROUP, "observation")],
                            out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    actor = ProbabilisticActor(mean, in_keys=[(GROUP, "loc"), (GROUP, "scale")],
                               out_keys=[(GROUP, "action")],
                               distribution_class=IndependentNormal,
                               return_log_prob=True,
                               log_prob_key=(GROUP, "action_log_prob"))
    central = config.critic == "mappo"
    critic_mlp = MultiAgentMLP(n_agent_inputs=obs_dim + (state_dim if central else 0),
                               n_agent_outputs=1, n_agents=num_robots, centralized=False,
                               share_params=True, depth=len(arch), num_cells=arch,
                               activation_class=torch.nn.Tanh)
    _init_mlp(critic_mlp, 1.0)
    value_out: list = [(GROUP, "state_value")]
    critic: TensorDictModule | Seq
    if central:
        critic = Seq(
            TensorDictModule(AgentState(), in_keys=[(GROUP, "observation"), "state"],
                             out_keys=[(GROUP, "critic_input")]),
            TensorDictModule(critic_mlp, in_keys=[(GROUP, "critic_input")],
                             out_keys=value_out))
    else:
        critic = TensorDictModule(critic_mlp, in_keys=[(GROUP, "observation")],
                                  out_keys=value_out)
    return actor, critic, actor_mlp, scale


def build_loss(config: TrainConfig, actor, critic):
    """TorchRL's :class:`~torchrl.objectives.multiagent.MAPPOLoss` (``critic="mappo"``) or
    :class:`~torchrl.objectives.multiagent.IPPOLoss` over ``actor`` and ``critic``, with
    the run's PPO settings, PopArt value normalisation (``value_norm``) and multi-agent GAE
    (module docstring)."""
    from torchrl.modules.value_norm import PopArtValueNorm
    from torchrl.objectives import ValueEstimators
    from torchrl.objectives.multiagent import IPPOLoss, MAPPOLoss

    value_norm = PopArtValueNorm(shape=1) if config.value_norm else None
    cls = MAPPOLoss if config.critic == "mappo" else IPPOLoss
    loss = cls(actor, critic, value_norm=value_norm, clip_epsilon=config.clip_range,
               entropy_bonus=config.ent_coef > 0, entropy_coeff=config.ent_coef,
               critic_coeff=config.vf_coef, loss_critic_type="l2",
               normalize_advantage=True, normalize_advantage_exclude_dims=())
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"),
                  value=(GROUP, "state_value"), done=(GROUP, "done"),
                  terminated=(GROUP, "terminated"), advantage=(GROUP, "advantage"),
                  value_target=(GROUP, "value_target"),
                  sample_log_prob=(GROUP, "action_log_prob"))
    loss.make_value_estimator(ValueEstimators.MAGAE, gamma=config.gamma,
                              lmbda=config.gae_lambda)
    return loss


def _dims(config: TrainConfig) -> dict:
    """Observation and state sizes and team size of ``config``'s env (from a one-copy probe)."""
    env = make_env(config.replace(n_envs=1, episode_lengths=()), seed=0)
    spec = env.observation_spec
    dims = {"obs": int(spec[GROUP, "observation"].shape[-1]),
            "state": int(spec["state"].shape[-1]),
            "robots": int(spec[GROUP, "observation"].shape[-2])}
    env.close()
    return dims


def _checkpoint_config(path: Path) -> TrainConfig:
    """The configuration of the run a checkpoint or final model belongs to (the finished
    run's summary, or an unfinished run's ``train_state.json``)."""
    from .policy import SUMMARY
    from .rundir import STATE_FILE

    for d in (path.parent, path.parent.parent):
        if (d / SUMMARY).is_file():
            return TrainConfig.from_dict(read_json(d / SUMMARY, "training summary")["config"])
        if (d / STATE_FILE).is_file():
            return TrainConfig.from_dict(read_json(d / STATE_FILE, "training state")["config"])
    from ..errors import InputError

    raise InputError(f"no train_summary.json or train_state.json next to {path} or one "
                     f"directory up: not a file of a torchrl training run")


def load_networks(path: str | Path):
    """``(actor, critic, loss)`` of a torchrl run: its directory (``torchrl_model.pt``) or a
    checkpoint ``checkpoints/torchrl_<t>_steps.pt`` (of a finished or an unfinished run),
    e.g. to continue in TorchRL, to check the export or to export a checkpoint."""
    import torch

    path = Path(path)
    if path.is_dir():
        path = path / FINAL_CHECKPOINT
    config = _checkpoint_config(path)
    saved = torch.load(path, map_location="cpu", weights_only=False)
    dims = saved.get("dims") or _dims(config)
    actor, critic, _, _ = build_modules(config, dims["obs"], dims["state"], dims["robots"])
    loss = build_loss(config, actor, critic)
    loss.load_state_dict(_params_only(saved["loss"]))
    return actor, critic, loss


def _params_only(state: dict) -> dict:
    """A loss state dict without a MultiAgentMLP's ``_empty_net`` entries (a stale view of
    its parameters that a stateful init can leave behind; the parameters are ``params``)."""
    return {k: v for k, v in state.items() if "._empty_net." not in k}


def export_checkpoint(checkpoint: str | Path, out: str | Path) -> Path:
    """Export the actor of a torchrl checkpoint as a small run directory ``out`` that
    ``mlccst eval`` and :func:`~.policy.load_trained` read (``policy.json``, ``policy.pt``
    and a ``train_summary.json`` with the run's config and the checkpoint's timesteps):
    how to evaluate a checkpoint while the run goes on. Returns ``out``."""
    from .policy import SUMMARY
    from .rllib_modules import export_policy

    checkpoint, out = Path(checkpoint), Path(out)
    config = _checkpoint_config(checkpoint)
    actor, _, _ = load_networks(checkpoint)
    mean = actor.module[0].module[0]  # TensorDictModule(Sequential(ResidualMean, scale))
    mlp, scale = mean.mlp, actor.module[0].module[1]
    out.mkdir(parents=True, exist_ok=True)
    obs_dim = int(mlp.n_agent_inputs)
    export_policy(export_weights(mlp, scale), out, config, obs_dim, 2, None,
                  {"backend": "torchrl", "critic": config.critic,
                   "checkpoint": str(checkpoint)})
    digits = "".join(ch for ch in checkpoint.stem if ch.isdigit())
    write_json(out / SUMMARY, {"config": config.to_dict(), "exported_from": str(checkpoint),
                               "timesteps": int(digits) if digits else None})
    return out


def export_weights(actor_mlp, scale) -> dict:
    """The actor in the exported format's terms (:func:`~.rllib_modules.export_policy`):
    ``{"shared": {"layers": [(W, b), ...], "log_std": (2,)}}``."""
    import torch

    net = actor_mlp.get_stateful_net(copy=True)
    layers = [(m.weight.detach().cpu().numpy().copy(), m.bias.detach().cpu().numpy().copy())
              for m in net.modules() if isinstance(m, torch.nn.Linear)]
    log_std = scale.state_independent_scale.detach().cpu().numpy().reshape(-1).copy()
    return {"shared": {"layers": layers, "log_std": log_std}}


class _Records:
    """Shield figures, episode records and update records with the SB3 backend's keys
    (:class:`~.callbacks.TrainingRecorder`), counted from the collector's batches."""

    def __init__(self, num_envs: int, num_robots: int, limits, state: dict | None = None):
        state = state or {}
        self.shield = dict(state.get("shield") or {
            "steps": 0, "intervened": 0, "fallbacks": 0, "collisions": 0,
            "disconnections": 0, "status_counts": {}, "max_applied_speed": None})
        self.episodes: list[dict] = list(state.get("episodes", []))
        self.updates: list[dict] = list(state.get("updates", []))
        self.n, self.b, self.limits = num_robots, num_envs, limits
        self._ret = np.zeros((num_envs, num_robots))
        self._len = np.zeros(num_envs, dtype=int)
        self._int = np.zeros(num_envs, dtype=int)

    def state(self) -> dict:
        return {"shield": self.shield, "episodes": self.episodes, "updates": self.updates}

    def add(self, data, timesteps: int) -> None:
        """Count one batch (B, T) collected after ``timesteps`` robot-steps."""
        from ..geometry import GEOM_TOL
        from ..shield.report import STATUSES

        nxt = data.get("next")
        info = nxt.get((GROUP, "info"))

        def team(key):  # a team figure, broadcast to every robot: robot 0's
            return info.get(key)[..., 0].cpu().numpy()

        reward = nxt.get((GROUP, "reward"))[..., 0].cpu().numpy()  # (B, T, N)
        done = nxt.get("done")[..., 0].cpu().numpy()  # (B, T)
        intervened = team("shield_intervened") > 0.5
        collided = ((team("min_robot_distance") < self.limits.r_safe - GEOM_TOL)
                    | (team("min_obstacle_distance") < self.limits.r_obs - GEOM_TOL))
        disconnected = (team("connected") < 0.5) | (team("all_subgroups_connected") < 0.5)
        s = self.shield
        s["steps"] += int(done.size)
        s["intervened"] += int(intervened.sum())
        s["fallbacks"] += int((team("shield_fallback") > 0.5).sum())
        s["collisions"] += int(collided.sum())
        s["disconnections"] += int(disconnected.sum())
        codes, counts = np.unique(team("shield_status").astype(int), return_counts=True)
        for code, c in zip(codes.tolist(), counts.tolist(), strict=True):
            name = STATUSES[code] if 0 <= code < len(STATUSES) else str(code)
            s["status_counts"][name] = s["status_counts"].get(name, 0) + int(c)
        per_step = self.b * self.n
        for t in range(done.shape[1]):
            self._ret += reward[:, t]
            self._len += 1
            self._int += intervened[:, t]
            for k in np.flatnonzero(done[:, t]).tolist():
                self.episodes.append({"timesteps": int(timesteps + (t + 1) * per_step),
                                      "copy": k, "num_robots": self.n,
                                      "length": int(self._len[k]),
                                      "return": float(self._ret[k].mean()),
                                      "interventions": int(self._int[k])})
                self._ret[k] = 0.0
                self._len[k] = 0
                self._int[k] = 0

    def summary(self) -> dict:
        s = dict(self.shield, status_counts=dict(self.shield["status_counts"]))
        steps = max(s["steps"], 1)
        for key in _FLAGS:
            s[f"{key}_fraction"] = s[key] / steps
        return s


class _Lagrangian:
    """The SB3 backend's PID Lagrange multiplier (:class:`~.callbacks.PIDLagrangian`, same
    update and state), applied to a batch's rewards instead of through the shields."""

    def __init__(self, limit: float, gains, state: dict | None = None):
        self.limit = float(limit)
        self.kp, self.ki, self.kd = (float(g) for g in gains)
        self.integral, self.multiplier = 0.0, 0.0
        self._prev: float | None = None
        self.history: list[dict] = []
        if state:
            self.integral = float(state["integral"])
            self.multiplier = float(state["multiplier"])
            self._prev = state["prev_error"]
            self.history = list(state["history"])

    def apply(self, data) -> float:
        """Charge the batch's rewards ``-lambda`` per corrected robot-step (in place); then
        update the multiplier from the batch's corrected fraction; returns that fraction."""
        corrected = data.get(("next", GROUP, "info", "shield_corrected")).unsqueeze(-1)
        reward = data.get(("next", GROUP, "reward"))
        data.set(("next", GROUP, "reward"), reward - self.multiplier * corrected)
        return float(corrected.mean())

    def update(self, cost: float, timesteps: int) -> None:
        error = cost - self.limit
        self.integral = max(0.0, self.integral + self.ki * error)
        de = 0.0 if self._prev is None else error - self._prev
        self._prev = error
        self.multiplier = max(0.0, self.kp * error + self.integral + self.kd * de)
        self.history.append({"timesteps": int(timesteps), "cost": cost,
                             "lambda": self.multiplier})

    def state(self) -> dict:
        return {"integral": self.integral, "multiplier": self.multiplier,
                "prev_error": self._prev, "history": list(self.history)}


def _limits(config: TrainConfig):
    """The run's world limits (r_safe, r_obs: what counts as a collision)."""
    from ..scenarios import load_scenario
    from ..shield.params import split_params

    return load_scenario(config.scenario, config.num_robots,
                         **split_params(config.params)[0]).limits


def _tb_writer(out: Path | None):
    if out is None:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is the train extra
        return None
    return SummaryWriter(str(out / "tb" / "torchrl_1"))


def learn(config: TrainConfig, rundir) -> object:
    """Train ``config`` with MAPPO / IPPO (module docstring) into ``rundir`` (a
    :class:`~.rundir.TrainRunDir` after ``open``, or ``None``: nothing written). Returns its
    :class:`~.results.TrainResult` (``model``: the exported :class:`~.policy.ExportedPolicy`)."""
    th = require("torch", "torchrl")
    require("torchrl", "torchrl")
    import torchrl
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from tqdm.auto import tqdm

    from ..experiments.workers import check_signals
    from .policy import ExportedPolicy
    from .results import TrainResult, versions, write_run_files
    from .rllib_modules import export_policy

    th.set_num_threads(config.torch_threads)
    out = rundir.path if rundir is not None else None
    last = latest_checkpoint(out / "checkpoints") if out is not None else None
    if last is not None and not last[1].name.startswith("torchrl_"):
        from ..errors import ConfigError

        raise ConfigError(f"{last[1]} is not a torchrl checkpoint; resume the run with the "
                          f"backend it was started with")
    state = read_json(last[2], "checkpoint state") if last is not None else {}
    start = int(last[0]) if last is not None else 0
    th.manual_seed(config.seed + start)
    env = make_env(config, config.seed + start)
    obs_spec = env.observation_spec
    num_robots = int(obs_spec[GROUP, "observation"].shape[-2])
    obs_dim = int(obs_spec[GROUP, "observation"].shape[-1])
    state_dim = int(obs_spec["state"].shape[-1])
    th.manual_seed(config.seed)
    actor, critic, actor_mlp, scale = build_modules(config, obs_dim, state_dim, num_robots)
    loss = build_loss(config, actor, critic)
    value_norm = loss.value_norm
    optim = th.optim.Adam(loss.parameters(), lr=config.learning_rate, eps=1e-5)
    if last is not None:
        saved = th.load(last[1], map_location="cpu", weights_only=False)
        loss.load_state_dict(_params_only(saved["loss"]))
        optim.load_state_dict(saved["optim"])
    frames = config.n_steps * config.n_envs  # team steps of the B copies per rollout
    per_frame = num_robots
    minibatch = max(1, min(config.batch_size // num_robots, frames))
    records = _Records(config.n_envs, num_robots, _limits(config), state.get("recorder"))
    lagrangian = (_Lagrangian(config.cost_limit, config.lagrangian_gains,
                              state.get("lagrangian"))
                  if config.cost_limit is not None else None)
    quiet = logging.getLogger("torchrl")  # its INFO lines on every buffer it makes
    level = quiet.level
    quiet.setLevel(logging.WARNING)
    caught = warnings.catch_warnings()
    caught.__enter__()
    warnings.filterwarnings("ignore", message="You requested advantage normalization",
                            category=UserWarning)  # standardised over all robots, as SB3
    collector = Collector(env, actor, frames_per_batch=frames, total_frames=-1, device="cpu",
                          auto_register_policy_transforms=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames),
                          sampler=SamplerWithoutReplacement(), batch_size=minibatch)
    writer = _tb_writer(out)
    bar = (tqdm(total=config.timesteps, initial=start, unit="step", desc="MAPPO (TorchRL)"
                if config.critic == "mappo" else "IPPO (TorchRL)", dynamic_ncols=True)
           if config.progress else None)
    timesteps, iteration = start, int(state.get("iterations", 0))
    freq = config.checkpoint_freq
    next_checkpoint = (start // freq + 1) * freq if freq else None
    t0 = time.perf_counter()

    def save_checkpoint(out: Path) -> None:
        folder = out / "checkpoints"
        folder.mkdir(parents=True, exist_ok=True)
        from ..experiments.records import atomic_path

        with atomic_path(folder / f"torchrl_{timesteps}_steps.pt") as tmp:
            th.save({"loss": loss.state_dict(), "optim": optim.state_dict()}, tmp)
        wall = float(state.get("wall_time_s", 0.0)) + time.perf_counter() - t0
        s = {"recorder": records.state(), "wall_time_s": wall, "iterations": iteration}
        if lagrangian is not None:
            s["lagrangian"] = lagrangian.state()
        write_json(folder / f"state_{timesteps}.json", s)

    try:
        for data in (collector if timesteps < config.timesteps else ()):
            check_signals()
            records.add(data, timesteps)
            timesteps += int(data.numel()) * per_frame
            cost = lagrangian.apply(data) if lagrangian is not None else None
            with th.no_grad():
                loss.value_estimator(data, params=loss.critic_network_params,
                                     target_params=loss.target_critic_network_params)
            buffer.empty()
            buffer.extend(data.reshape(-1))
            sums: dict[str, float] = {}
            count = 0
            for _ in range(config.n_epochs):
                for _ in range(max(frames // minibatch, 1)):
                    batch = buffer.sample()
                    vals = loss(batch)
                    total = vals["loss_objective"] + vals["loss_critic"]
                    if "loss_entropy" in vals.keys():
                        total = total + vals["loss_entropy"]
                    optim.zero_grad()
                    total.backward()
                    th.nn.utils.clip_grad_norm_(loss.parameters(), config.max_grad_norm)
                    optim.step()
                    for key in ("loss_objective", "loss_critic", "loss_entropy", "entropy",
                                "kl_approx", "clip_fraction", "explained_variance"):
                        if key in vals.keys():
                            sums[key] = sums.get(key, 0.0) + float(vals[key].detach().mean())
                    count += 1
            collector.update_policy_weights_()
            iteration += 1
            if lagrangian is not None and cost is not None:
                lagrangian.update(cost, timesteps)
            rec = {"timesteps": timesteps, "n_updates": iteration * config.n_epochs,
                   **{_UPDATE_NAMES.get(k, k): v / max(count, 1) for k, v in sums.items()},
                   "std": float(scale.state_independent_scale.detach().exp().mean())}
            if value_norm is not None:
                rec["value_norm_scale"] = float(value_norm.scale().mean())
            records.updates.append(rec)
            _log(writer, records, rec, timesteps, lagrangian)
            if bar is not None:
                bar.update(int(data.numel()) * per_frame)
                bar.set_postfix(_postfix(records), refresh=False)
            if next_checkpoint is not None and out is not None and timesteps >= next_checkpoint:
                save_checkpoint(out)
                next_checkpoint = (timesteps // freq + 1) * freq
            if timesteps >= config.timesteps:
                break
        elapsed = time.perf_counter() - t0
        wall = elapsed + float(state.get("wall_time_s", 0.0))
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
        collector.shutdown()
        env.close()
        quiet.setLevel(level)
        caught.__exit__(None, None, None)

    summary = {
        "run_id": rundir.run_id if rundir is not None else None,
        "config": config.to_dict(),
        "timesteps": int(timesteps),
        "resumed_at": start if last is not None else None,
        "team_steps": int(records.shield["steps"]),
        "wall_time_s": wall,
        "timesteps_per_s": (timesteps - start) / elapsed if timesteps > start else None,
        "num_slots": num_robots * config.n_envs,
        "team_sizes": [num_robots] * config.n_envs,
        "episodes": records.episodes,
        "updates": records.updates,
        "shield": records.summary(),
        "shield_wrappers": None,
        "lagrangian": lagrangian.history if lagrangian is not None else None,
        "versions": dict(versions(), torchrl=torchrl.__version__),
        "torchrl": {"critic": config.critic, "loss": type(loss).__name__,
                    "value_norm": "PopArtValueNorm" if value_norm is not None else None,
                    "num_envs": config.n_envs, "frames_per_batch": frames,
                    "minibatch_team_steps": minibatch, "iterations": iteration,
                    "critic_inputs": ["observation", "state"] if config.critic == "mappo"
                    else ["observation"]},
    }
    weights = export_weights(actor_mlp, scale)
    source = {"backend": "torchrl", "torchrl": torchrl.__version__, "critic": config.critic,
              "checkpoint": FINAL_CHECKPOINT}
    files: dict = {}
    if out is None:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            model = ExportedPolicy(export_policy(weights, Path(tmp), config, obs_dim, 2, None,
                                                 source))
    else:
        files["model"] = export_policy(weights, out, config, obs_dim, 2, None, source)
        model = ExportedPolicy(files["model"])
        th.save({"loss": loss.state_dict(),
                 "dims": {"obs": obs_dim, "state": state_dim, "robots": num_robots}},
                out / FINAL_CHECKPOINT)
        files["torchrl_model"] = out / FINAL_CHECKPOINT
        label = f"shield={config.shield} ({config.critic.upper()}, TorchRL)"
        write_run_files(out, config, summary, files, label)
    return TrainResult(model=model, summary=summary, files=files)


#: ClipPPOLoss's figures under SB3's names in ``updates``
_UPDATE_NAMES = {"loss_objective": "policy_gradient_loss", "loss_critic": "value_loss",
                 "loss_entropy": "entropy_loss", "kl_approx": "approx_kl"}


def _postfix(records: _Records) -> dict:
    post = {"interv": f"{records.summary()['intervened_fraction']:.2f}"}
    if records.episodes:
        post["ret"] = f"{np.mean([e['return'] for e in records.episodes[-10:]]):.1f}"
    return post


def _log(writer, records: _Records, update: dict, timesteps: int, lagrangian) -> None:
    if writer is None:
        return
    for key, v in update.items():
        if key not in ("timesteps", "n_updates"):
            writer.add_scalar(f"train/{key}", v, timesteps)
    s = records.summary()
    for key in ("intervened_fraction", "fallbacks", "collisions", "disconnections"):
        writer.add_scalar(f"shield/{key}", s[key], timesteps)
    if records.episodes:
        recent = records.episodes[-10 * records.b:]
        writer.add_scalar("episode/team_return_mean",
                          float(np.mean([e["return"] for e in recent])), timesteps)
    if lagrangian is not None and lagrangian.history:
        writer.add_scalar("lagrangian/cost", lagrangian.history[-1]["cost"], timesteps)
        writer.add_scalar("lagrangian/lambda", lagrangian.multiplier, timesteps)
