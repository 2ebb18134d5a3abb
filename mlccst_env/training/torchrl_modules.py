"""The pieces of the torchrl backend (:mod:`.torchrl_backend`): the batched env with drawn
episode lengths, the shared actor and the (centralised or decentralised) critic, the PPO
loss, and a checkpoint's networks (load, export as the plain-torch policy ``mlccst eval``
reads). The training loop itself is :func:`.torchrl_backend.learn`.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..experiments.records import read_json, write_json
from .config import TrainConfig

__all__ = ["FINAL_CHECKPOINT", "GROUP", "build_loss", "build_modules",
           "export_checkpoint", "export_weights", "load_networks", "make_env"]

#: the finished run's networks (state dicts), beside the exported policy
FINAL_CHECKPOINT = "torchrl_model.pt"
GROUP = "robot"


def make_env(config: TrainConfig, seed: int):
    """The batched training env of ``config`` (module docstring), seeded with ``seed``."""
    from ..torchrl import LOSCoordinationEnv

    kwargs = config.env_kwargs()
    lengths = config.episode_lengths
    num_robots = kwargs.pop("num_robots")
    knobs = dict(config.shield_kwargs(), correction_penalty=config.correction_penalty,
                 intervention_penalty=config.intervention_penalty)
    # drawn episode lengths are each copy's own max_cycles (what time_left observes); no
    # lambda_2 infos (nothing in training reads them; observations and rewards are the same)
    env = LOSCoordinationEnv(num_envs=config.n_envs, num_robots=num_robots,
                             shield=config.shield, group_map=GROUP, return_state=True,
                             shield_params=knobs, episode_lengths=lengths or None,
                             info_level="basic", map_workers=config.map_workers, **kwargs)
    env.set_seed(int(seed))
    return env


def _modules_classes():
    """The small ``nn.Module`` classes of the networks (defined once torch is imported)."""
    import torch

    class SharedMLP(torch.nn.Module):
        """One MLP (tanh between the layers) applied to every robot's row (..., n, inputs):
        what TorchRL's ``MultiAgentMLP(centralized=False, share_params=True)`` computes,
        as plain modules (no parameter swap into a meta copy on every call, which was a
        tenth of a training run's time), with its state-dict keys (``params.0.weight``,
        ...), so checkpoints of either load into the other. The same construction order
        draws the same initial weights from torch's generator."""

        def __init__(self, n_agent_inputs: int, n_agent_outputs: int, num_cells):
            super().__init__()
            self.n_agent_inputs, self.n_agent_outputs = int(n_agent_inputs), int(n_agent_outputs)
            sizes = [self.n_agent_inputs, *num_cells, self.n_agent_outputs]
            layers: list = []
            for k in range(len(sizes) - 1):
                if k:
                    layers.append(torch.nn.Tanh())
                layers.append(torch.nn.Linear(sizes[k], sizes[k + 1]))
            self.params = torch.nn.Sequential(*layers)

        def forward(self, inputs):
            return self.params(inputs)

    class ResidualMean(torch.nn.Module):
        """The actor's mean: the shared MLP's output, plus the observation's scripted
        command (its last two entries) on the first two outputs for a residual policy (a
        third output, the escape vote, is the MLP's own)."""

        def __init__(self, mlp, residual: bool):
            super().__init__()
            self.mlp, self.residual = mlp, bool(residual)

        def forward(self, obs):
            out = self.mlp(obs)
            if not self.residual:
                return out
            cmd = obs[..., -2:]
            if out.shape[-1] > 2:
                cmd = torch.nn.functional.pad(cmd, (0, out.shape[-1] - 2))
            return out + cmd

    class AgentState(torch.nn.Module):
        """Each robot's critic input: its observation and the env's global state."""

        def forward(self, obs, state):
            return torch.cat([obs, state.unsqueeze(-2).expand(*obs.shape[:-1], -1)], -1)

    return ResidualMean, AgentState, SharedMLP


def _init_mlp(mlp, last_gain: float, zero_last: bool = False) -> None:
    """SB3's initialisation of a shared MLP, in place: orthogonal weights (gain sqrt 2,
    ``last_gain`` for the output layer; zero with ``zero_last``), zero biases."""
    import torch

    linears = [m for m in mlp.modules() if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for k, layer in enumerate(linears):
            last = k == len(linears) - 1
            torch.nn.init.orthogonal_(layer.weight, gain=last_gain if last else math.sqrt(2))
            torch.nn.init.zeros_(layer.bias)
            if last and zero_last:
                layer.weight.zero_()


def build_modules(config: TrainConfig, obs_dim: int, state_dim: int, num_robots: int):
    """``(actor, critic, actor_mlp, scale)``: the ProbabilisticActor, the critic
    TensorDictModule, the actor's shared MLP and its AddStateIndependentNormalScale (the
    last two are what :func:`export_weights` exports)."""
    import torch
    from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
    from tensordict.nn import TensorDictSequential as Seq
    from torchrl.modules import ProbabilisticActor
    from torchrl.modules.distributions import IndependentNormal

    ResidualMean, AgentState, SharedMLP = _modules_classes()
    arch = list(config.net_arch)
    actor_mlp = SharedMLP(obs_dim, config.action_dim, arch)
    _init_mlp(actor_mlp, 0.01, zero_last=config.zero_output)
    scale = AddStateIndependentNormalScale(config.action_dim, scale_mapping="exp",
                                           init_value=float(config.log_std_init))
    if config.escape_trigger:  # the vote's own start (TrainConfig.trigger_init)
        with torch.no_grad():
            actor_mlp.params[-1].bias[2] = float(config.trigger_init)
            if config.trigger_log_std_init is not None:
                scale.state_independent_scale[2] = float(config.trigger_log_std_init)
    mean = TensorDictModule(torch.nn.Sequential(ResidualMean(actor_mlp, config.residual), scale),
                            in_keys=[(GROUP, "observation")],
                            out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    actor = ProbabilisticActor(mean, in_keys=[(GROUP, "loc"), (GROUP, "scale")],
                               out_keys=[(GROUP, "action")],
                               distribution_class=IndependentNormal,
                               return_log_prob=True,
                               log_prob_key=(GROUP, "action_log_prob"))
    central = config.critic == "mappo"
    critic_mlp = SharedMLP(obs_dim + (state_dim if central else 0), 1, arch)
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
    env = make_env(config.replace(n_envs=1, episode_lengths=(), map_workers=0), seed=0)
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
    export_policy(export_weights(mlp, scale), out, config, obs_dim, config.action_dim, None,
                  {"backend": "torchrl", "critic": config.critic,
                   "checkpoint": str(checkpoint)})
    digits = "".join(ch for ch in checkpoint.stem if ch.isdigit())
    write_json(out / SUMMARY, {"config": config.to_dict(), "exported_from": str(checkpoint),
                               "timesteps": int(digits) if digits else None})
    return out


def export_weights(actor_mlp, scale) -> dict:
    """The actor in the exported format's terms (:func:`~.rllib_modules.export_policy`):
    ``{"shared": {"layers": [(W, b), ...], "log_std": (action_dim,)}}``."""
    import torch

    layers = [(m.weight.detach().cpu().numpy().copy(), m.bias.detach().cpu().numpy().copy())
              for m in actor_mlp.modules() if isinstance(m, torch.nn.Linear)]
    log_std = scale.state_independent_scale.detach().cpu().numpy().reshape(-1).copy()
    return {"shared": {"layers": layers, "log_std": log_std}}
