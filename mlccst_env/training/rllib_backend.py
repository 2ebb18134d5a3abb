"""PPO on RLlib (``TrainConfig.backend="rllib"``, ``mlccst train --backend rllib``): the same
env, PPO settings, run directory and summary as the SB3 backend, on Ray.

:func:`mlccst_env.training.train` calls :func:`learn` for such a config. RLlib 2.60+ on its
new API stack (RLModule, Learner, EnvRunner), ``pip install 'mlccst_env[rllib]'`` (RLlib pins
an older Gymnasium, so it lives in a venv of its own: ``make rllib-check``); ray is imported
only here, when a run starts.

**Env.** Each copy is :func:`~.adapter.make_parallel_env` (the StepRecorder over the shield)
under RLlib's ``ParallelPettingZooEnv`` (:class:`~.rllib_env.ShieldedMultiAgentEnv`,
registered with ``ray.tune.registry.register_env``); copy k starts from ``seed + k`` as in the
SB3 backend. ``n_envs`` copies per env runner; ``num_env_runners`` K = 0 samples in this
process (the default), K >= 1 in K Ray actors (``K * n_envs`` copies).

**Policies.** One RLModule shared by all robots (``policies="shared"``, module ``shared``),
or one per subgroup (``"subgroup"``: ``subgroup_0`` ...; robot i to the module of its
subgroup). Each is RLlib's default PPO module with separate policy and value MLPs
(``net_arch``, tanh), a state-independent log std and SB3's initialisation: orthogonal
weights (gain sqrt 2 for hidden layers, 0.01 for the action mean, 1 for the value; zero
biases), log std ``log_std_init``, and for a residual run the action mean layer at zero.

**PPO settings** (:func:`ppo_settings`; steps are robot-steps, ``count_steps_by=
"agent_steps"``), SB3 name -> RLlib name:

=========================  =====================================================
``n_steps`` per copy       ``train_batch_size_per_learner = n_steps * N * copies``
                           (SB3's rollout), ``rollout_fragment_length = n_steps N``
``batch_size``             ``minibatch_size`` (at most the batch)
``n_epochs``               ``num_epochs``
``learning_rate``          ``lr`` (constant)
``gamma``, ``gae_lambda``  ``gamma``, ``lambda_``
``clip_range``             ``clip_param``
``ent_coef``, ``vf_coef``  ``entropy_coeff``, ``vf_loss_coeff``
``max_grad_norm``          ``grad_clip`` with ``grad_clip_by="global_norm"``
(none)                     ``use_kl_loss=False``, ``vf_clip_param=inf``: SB3 has
                           neither a KL term nor a clipped value loss
=========================  =====================================================

What still differs: RLlib standardises the advantages over the whole batch (SB3 per
minibatch), its Adam has eps 1e-8 (SB3 1e-5), and it bootstraps a truncated episode from the
value of its last observation inside GAE (SB3 adds ``gamma V`` to the last reward).

**Outputs** (in the run directory of :mod:`.rundir`, as for SB3): ``policy.json`` +
``policy.pt`` (the exported policy network, loaded without ray by
:class:`~.policy.ExportedPolicy`; per-subgroup modules ``policy_<module>.pt``),
``rllib_checkpoint/`` (RLlib's own final ``Algorithm`` checkpoint), ``checkpoints/``
(``rllib_<t>_steps/`` + ``state_<t>.json`` every ``checkpoint_freq`` timesteps, what
``resume`` continues from), ``tb/`` (TensorBoard, with tensorboardX), ``train_summary.json``
(the SB3 backend's keys, plus ``rllib``: policies, runners and the settings above) and
``learning_curve.png``.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from .. import validation as V
from ..errors import ConfigError, interrupt_of, reason, require
from ..experiments.records import write_json
from .checkpoints import damaged, latest_checkpoint, read_state
from .config import RLLIB_POLICIES as POLICIES
from .config import TrainConfig
from .rllib_modules import actor_weights, export_policy, init_modules
from .rllib_records import (
    Shields,
    collect,
    log,
    postfix,
    shield_stats,
    tb_writer,
    update_record,
)

__all__ = ["ENV_NAME", "POLICIES", "RLlibOptions", "export_policy", "learn", "ppo_settings"]

#: the name the env creator is registered under
ENV_NAME = "mlccst_los_coordination"
#: RLlib's own checkpoint of the finished run
FINAL_CHECKPOINT = "rllib_checkpoint"
#: SB3's names of the update figures RLlib reports (``updates`` of the summary)


@dataclass(frozen=True)
class RLlibOptions:
    """How an RLlib run is laid out (not part of :class:`TrainConfig`: the same config trains
    with either backend).

    :param policies: ``"shared"`` (one module for every robot) or ``"subgroup"`` (one per
        subgroup). A resumed run keeps the one it started with.
    :param num_env_runners: Ray env-runner actors sampling ``n_envs`` copies each (0: sample
        in this process).
    :param address: a Ray cluster to join (``"HEAD:6379"``, ``"auto"``); ``None`` starts a
        private local runtime with ``max(cores, num_env_runners)`` CPUs and no dashboard.
    """

    policies: str = "shared"
    num_env_runners: int = 0
    address: str | None = None

    def __post_init__(self):
        V.choice("", "rllib policies", self.policies, POLICIES)
        V.integer("", "num_env_runners", self.num_env_runners, low=0)
        if self.address is not None and (not isinstance(self.address, str)
                                         or not self.address.strip()):
            raise ConfigError(f"address must be 'HOST:PORT', 'auto' or None, got "
                              f"{self.address!r}")


class _AgentToModule:
    """Picklable ``policy_mapping_fn``: robot name -> module id."""

    def __init__(self, mapping: dict[str, str]):
        self.mapping = dict(mapping)

    def __call__(self, agent_id, episode=None, **kwargs) -> str:
        return self.mapping[agent_id]


def _modules(probe, policies: str) -> tuple[list[str], dict[str, str]]:
    """Module ids (subgroup order) and the robot -> module map of the env ``probe``."""
    agents = list(probe.possible_agents)
    if policies == "shared":
        return ["shared"], {a: "shared" for a in agents}
    groups = np.asarray(probe.unwrapped.scenario.groups)
    m = int(probe.unwrapped.scenario.num_subgroups)
    return ([f"subgroup_{g}" for g in range(m)],
            {a: f"subgroup_{int(groups[i])}" for i, a in enumerate(agents)})


def ppo_settings(config: TrainConfig, num_robots: int, copies: int) -> dict:
    """RLlib's PPO settings for ``config`` (module docstring): ``copies`` env copies of
    ``num_robots`` robots."""
    batch = config.n_steps * num_robots * copies
    return {"train_batch_size_per_learner": batch,
            "minibatch_size": min(config.batch_size, batch),
            "num_epochs": config.n_epochs, "lr": config.learning_rate, "gamma": config.gamma,
            "lambda_": config.gae_lambda, "clip_param": config.clip_range,
            "entropy_coeff": config.ent_coef, "vf_loss_coeff": config.vf_coef,
            "grad_clip": config.max_grad_norm, "grad_clip_by": "global_norm",
            "use_kl_loss": False, "vf_clip_param": math.inf}


def _algorithm_config(config: TrainConfig, options: RLlibOptions, modules: list[str],
                      mapping: dict[str, str], num_robots: int, seed: int):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    copies = config.n_envs * max(options.num_env_runners, 1)
    settings = ppo_settings(config, num_robots, copies)
    model = DefaultModelConfig(fcnet_hiddens=list(config.net_arch), fcnet_activation="tanh",
                               head_fcnet_hiddens=[], free_log_std=True,
                               vf_share_layers=False)
    return (PPOConfig()
            .api_stack(enable_rl_module_and_learner=True,
                       enable_env_runner_and_connector_v2=True)
            .framework("torch")
            .environment(ENV_NAME, env_config={"config": config.to_dict(), "seed": seed},
                         disable_env_checking=True)  # its random step would count as training
            .env_runners(num_env_runners=options.num_env_runners,
                         num_envs_per_env_runner=config.n_envs,
                         rollout_fragment_length=config.n_steps * num_robots,
                         num_cpus_per_env_runner=1, sample_timeout_s=None)
            .learners(num_learners=0)
            .multi_agent(policies=set(modules), policy_mapping_fn=_AgentToModule(mapping),
                         count_steps_by="agent_steps")
            .rl_module(model_config=model)
            .training(**settings)
            .debugging(seed=seed, log_level="ERROR"))


def learn(config: TrainConfig, rundir, options: RLlibOptions | None = None):
    """Train ``config`` with RLlib's PPO (module docstring) into ``rundir`` (a
    :class:`~.rundir.TrainRunDir` after ``open``, or ``None``: nothing written); what
    :func:`mlccst_env.training.train` runs for ``backend="rllib"``. Returns its
    :class:`~.ppo.TrainResult` (``model``: the exported :class:`~.policy.ExportedPolicy`)."""
    ray = require("ray", "rllib")
    require("ray.rllib", "rllib")
    th = require("torch", "rllib")
    from ray.tune.registry import register_env

    from ..experiments.ray_backend import _connect
    from .adapter import make_parallel_env
    from .policy import ExportedPolicy
    from .results import TrainResult, versions, wrapper_stats, write_run_files
    from .rllib_env import make_env
    from .shield_totals import new_totals

    options = options or RLlibOptions()
    out = rundir.path if rundir is not None else None
    last = latest_checkpoint(out / "checkpoints") if out is not None else None
    state: dict = {}
    if last is not None:
        try:
            state = read_state(last[2])
        except ConfigError as exc:
            raise damaged(last, reason(exc)) from None
    if state.get("policies"):  # a resumed run keeps its module layout
        options = RLlibOptions(state["policies"], options.num_env_runners, options.address)
    start = int(last[0]) if last is not None else 0
    th.set_num_threads(config.torch_threads)
    probe = make_parallel_env(config)
    agents = list(probe.possible_agents)
    obs_dim = int(probe.observation_space(agents[0]).shape[0])
    action_dim = int(probe.action_space(agents[0]).shape[0])
    layout = probe.unwrapped.obs_layout
    modules, mapping = _modules(probe, options.policies)
    probe.close()
    route = None if options.policies == "shared" else {
        "by": "subgroup", "slice": [layout.slice("subgroup").start,
                                    layout.slice("subgroup").stop], "modules": modules}
    seed = config.seed + start  # a resumed run starts fresh episodes, as in the SB3 backend
    algo_config = _algorithm_config(config, options, modules, mapping, len(agents), seed)
    quiet = [logging.getLogger(n) for n in ("ray.rllib", "ray.tune", "ray.train")]
    levels = [lg.level for lg in quiet]
    for lg in quiet:
        lg.setLevel(logging.ERROR)
    started = _connect(ray, max(os.cpu_count() or 1, options.num_env_runners),
                       options.address)
    algo = writer = bar = None
    try:
        register_env(ENV_NAME, make_env)
        algo = algo_config.build_algo()
        if last is not None:
            try:
                algo.restore_from_path(str(last[1].resolve()))
            except Exception as exc:  # noqa: BLE001 - Ray raises many kinds for a bad file
                if interrupt_of(exc) is not None:
                    raise
                raise damaged(last, reason(exc)) from None
        else:
            algo.learner_group.foreach_learner(partial(
                init_modules, modules=modules, log_std_init=config.log_std_init,
                residual=config.zero_output, seed=config.seed))
        algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group,
                                           inference_only=True, timeout_seconds=60.0)
        recorder = state.get("recorder") or {"shield": new_totals(), "episodes": [],
                                             "updates": []}
        writer = tb_writer(out)
        if config.progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=config.timesteps, initial=start, unit="step", desc="PPO (RLlib)",
                       dynamic_ncols=True)
        t0 = time.perf_counter()
        timesteps, iteration = start, int(state.get("iterations", 0))
        freq = config.checkpoint_freq
        next_checkpoint = (start // freq + 1) * freq if freq else None
        copies = 0
        while timesteps < config.timesteps:
            result = algo.train()
            iteration += 1
            before = timesteps
            timesteps, copies = collect(algo, recorder, timesteps)
            update = update_record(result, modules, timesteps, iteration * config.n_epochs)
            recorder["updates"].append(update)
            log(writer, recorder, update, timesteps, copies)
            if bar is not None:
                bar.update(timesteps - before)
                bar.set_postfix(postfix(recorder), refresh=False)
            if next_checkpoint is not None and out is not None and timesteps >= next_checkpoint:
                wall = float(state.get("wall_time_s", 0.0)) + time.perf_counter() - t0
                _checkpoint(algo, out / "checkpoints", timesteps,
                            {"recorder": recorder, "wall_time_s": wall,
                             "iterations": iteration, "policies": options.policies})
                next_checkpoint = (timesteps // freq + 1) * freq
        elapsed = time.perf_counter() - t0
        wall = elapsed + float(state.get("wall_time_s", 0.0))
        stats = [s for r in algo.env_runner_group.foreach_env_runner(shield_stats) for s in r]
        weights = algo.learner_group.foreach_learner(partial(actor_weights, modules=modules))
        weights = next(iter(weights)).get()
        if out is not None:
            algo.save_to_path(str((out / FINAL_CHECKPOINT).resolve()))
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
        if algo is not None:
            logdir = getattr(algo, "logdir", None)
            algo.stop()
            if logdir and os.path.isdir(logdir) and not os.listdir(logdir):
                shutil.rmtree(logdir, ignore_errors=True)  # Tune's empty ~/ray_results dir
        if started:
            ray.shutdown()
        for lg, level in zip(quiet, levels, strict=True):
            lg.setLevel(level)

    from .callbacks import TrainingRecorder  # the SB3 backend's summary figures

    tally = TrainingRecorder([len(agents)] * max(copies, 1))
    tally.load_state(recorder)
    team_sizes = [len(agents)] * max(copies, 1)
    summary = {
        "run_id": rundir.run_id if rundir is not None else None,
        "config": config.to_dict(),
        "timesteps": int(timesteps),
        "resumed_at": start if last is not None else None,
        "team_steps": int(recorder["shield"]["steps"]),
        "wall_time_s": wall,
        "timesteps_per_s": (timesteps - start) / elapsed if timesteps > start else None,
        "num_slots": sum(team_sizes),
        "team_sizes": team_sizes,
        "episodes": recorder["episodes"],
        "updates": recorder["updates"],
        "shield": tally.shield_summary(),
        "shield_wrappers": wrapper_stats(Shields(stats)) if stats else None,
        "lagrangian": None,
        "versions": dict(versions(), ray=ray.__version__),
        "rllib": {"policies": options.policies, "modules": modules,
                  "num_env_runners": options.num_env_runners,
                  "num_envs_per_env_runner": config.n_envs, "address": options.address,
                  "iterations": iteration,
                  "ppo": {k: "inf" if v == math.inf else v  # JSON has no infinity
                          for k, v in ppo_settings(config, len(agents), max(copies, 1)).items()}},
    }
    files: dict = {}
    source = {"backend": "rllib", "ray": ray.__version__, "policies": options.policies,
              "module_class": "DefaultPPOTorchRLModule", "checkpoint": FINAL_CHECKPOINT}
    if out is None:  # the exported policy in memory only
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            model = ExportedPolicy(export_policy(weights, Path(tmp), config, obs_dim,
                                                 action_dim, route, source))
    else:
        files["model"] = export_policy(weights, out, config, obs_dim, action_dim, route,
                                       source)
        model = ExportedPolicy(files["model"])
        files["rllib_checkpoint"] = out / FINAL_CHECKPOINT
        write_run_files(out, config, summary, files, f"shield={config.shield} (RLlib)")
    return TrainResult(model=model, summary=summary, files=files)


def _checkpoint(algo, folder: Path, timesteps: int, state: dict) -> Path:
    """RLlib's checkpoint ``rllib_<t>_steps/`` (written beside, then renamed) and then its
    ``state_<t>.json``, so the newest pair with both is complete."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"rllib_{timesteps}_steps"
    tmp = folder / f".{path.name}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp.resolve()))
    shutil.rmtree(path, ignore_errors=True)
    tmp.rename(path)
    write_json(folder / f"state_{timesteps}.json", state)
    return path
