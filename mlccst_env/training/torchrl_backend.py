"""MAPPO and IPPO on the batched TorchRL env (``TrainConfig.backend="torchrl"``, ``mlccst
train --backend torchrl``): the same configuration, run directory, summary, checkpoints and
exported policy as the SB3 and RLlib backends, from TorchRL's own pieces.

:func:`mlccst_env.training.train` calls :func:`learn` for such a config. Nothing here is a
hand-written PPO: the loss is TorchRL's :class:`~torchrl.objectives.multiagent.MAPPOLoss` /
:class:`~torchrl.objectives.multiagent.IPPOLoss` (both :class:`~torchrl.objectives.ClipPPOLoss`
with TorchRL's multi-agent GAE), the networks are what
:class:`~torchrl.modules.MultiAgentMLP` computes with shared parameters (one MLP on every
robot's row; plain torch modules with its state-dict keys, so its parameter swap does not run
on every call: ``torchrl_modules.SharedMLP``, equal to it bit for bit), the value
normalisation is :class:`~torchrl.modules.value_norm.PopArtValueNorm`, the samples come
from a :class:`~torchrl.collectors.Collector` and the minibatches from a
:class:`~torchrl.data.ReplayBuffer` without replacement (the TorchRL multi-agent PPO
tutorial's loop).

**Env.** One :class:`mlccst_env.torchrl.LOSCoordinationEnv` of ``n_envs`` copies (its batch
size B), group ``"robot"`` of N, ``return_state=True``; the run's env options, reward terms
and shield knobs as :meth:`TrainConfig.env_kwargs` / :meth:`TrainConfig.shield_kwargs` give
them to the other backends. Copy b starts from ``seed + b`` (``set_seed``); a resumed run
from ``seed + timesteps``. ``episode_lengths`` are drawn per copy and episode by the batched
env itself (its ``episode_lengths``: each copy's ``max_cycles``, which its ``time_left``
observation reads), from generators seeded ``[seed + b, 0x1E]``.

**Actor.** One network shared by all robots (``MultiAgentMLP(centralized=False,
share_params=True)``'s computation, ``net_arch``, tanh) giving the mean of a diagonal
Gaussian with a state-independent log std (``AddStateIndependentNormalScale``, from
``log_std_init``), SB3's initialisation (orthogonal, gain sqrt 2, 0.01 for the mean
layer). With ``residual`` the mean is the network's output plus the scripted command the
observation carries (the last two entries), and the mean layer starts at zero: the sampled
action is the residual policy's sample, composed as :func:`~.residual.compose` does (the
env clips to the box).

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
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import require
from ..experiments.records import read_json, write_json
from .checkpoints import latest_checkpoint
from .config import TrainConfig
from .shield_totals import new_totals, summarize
from .torchrl_modules import (  # noqa: F401 - the backend's public names
    FINAL_CHECKPOINT,
    GROUP,
    _params_only,
    build_loss,
    build_modules,
    export_checkpoint,
    export_weights,
    load_networks,
    make_env,
)

__all__ = ["FINAL_CHECKPOINT", "build_loss", "build_modules",
           "export_checkpoint", "export_weights", "learn", "load_networks", "make_env"]


class _Records:
    """Shield figures, episode records and update records with the SB3 backend's keys
    (:class:`~.callbacks.TrainingRecorder`), counted from the collector's batches."""

    def __init__(self, num_envs: int, num_robots: int, limits, state: dict | None = None):
        state = state or {}
        self.shield: dict[str, Any] = dict(state.get("shield") or new_totals())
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
        speed = info.get("applied_speed")  # (B, T, N) m/s, as the other backends count it
        s["max_applied_speed"] = max(float(s["max_applied_speed"]), float(speed.max()))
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
        return summarize(self.shield)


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


def _limits(env):
    """The run's world limits (r_safe, r_obs: what counts as a collision), from the env's
    copies: the scenario as ``parallel_env`` resolves it for every backend (a built-in, a
    file, ``"random"`` / ``"random:S"``), not loaded again from the config."""
    return getattr(env, "base_env", env).copies[0].unwrapped.limits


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
    # foreach: the multi-tensor Adam and norm clip, the single-tensor ones' numbers in fewer
    # calls (checked equal to the last bit on training runs)
    optim = th.optim.Adam(loss.parameters(), lr=config.learning_rate, eps=1e-5, foreach=True)
    if last is not None:
        saved = th.load(last[1], map_location="cpu", weights_only=False)
        loss.load_state_dict(_params_only(saved["loss"]))
        optim.load_state_dict(saved["optim"])
    frames = config.n_steps * config.n_envs  # team steps of the B copies per rollout
    per_frame = num_robots
    minibatch = max(1, min(config.batch_size // num_robots, frames))
    records = _Records(config.n_envs, num_robots, _limits(env), state.get("recorder"))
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

    needed = [*loss.in_keys, (GROUP, "advantage"), (GROUP, "value_target")]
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
            # only what the loss reads: every minibatch is a gather of its rows, and the
            # collected batch carries ~30 info and next-step entries per robot besides
            buffer.extend(data.select(*needed, strict=False).reshape(-1))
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
                    th.nn.utils.clip_grad_norm_(loss.parameters(), config.max_grad_norm,
                                                foreach=True)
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
            model = ExportedPolicy(export_policy(weights, Path(tmp), config, obs_dim,
                                                 config.action_dim, None, source))
    else:
        files["model"] = export_policy(weights, out, config, obs_dim, config.action_dim, None,
                                       source)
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
