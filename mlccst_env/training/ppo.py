"""PPO with one policy shared by all robots and the shield in the loop: :func:`train`.

Outputs under ``out_dir`` (a run directory: :mod:`.rundir`; refused when it holds another run
unless ``overwrite``, built beside it and swapped in complete, resumable with ``resume``):

=========================  ================================================================
``final_model.zip``        the trained SB3 PPO model
``checkpoints/``           ``ppo_<timesteps>_steps.zip`` and ``state_<timesteps>.json`` every
                           ``checkpoint_freq`` timesteps (what ``resume`` continues from)
``tb/``                    TensorBoard logs (SB3's ``rollout/``, ``train/``, plus ``shield/``,
                           ``episode/`` and, with ``cost_limit``, ``lagrangian/``)
``train_summary.json``     configuration, run id, timesteps, wall time, throughput,
                           episode-return curve, PPO losses per update, shield statistics,
                           the Lagrange multiplier's history
``learning_curve.png``     episode return (robots' mean) against timesteps (needs matplotlib)
``run.json``               the manifest: run id, kind ``train``, every file's size and hash
=========================  ================================================================

With ``config.backend="rllib"`` the same run directory is written by RLlib's PPO
(:mod:`.rllib_backend`), with the exported network ``policy.json`` + ``policy.pt`` in place of
``final_model.zip``; with ``config.backend="torchrl"`` by MAPPO / IPPO on the batched TorchRL
env (:mod:`.torchrl_backend`), with the same exported network.

Load a trained policy with :func:`~mlccst_env.training.load_trained` (policy and the shielded
env it was trained in) or :class:`~mlccst_env.training.TrainedPolicy`.
"""

from __future__ import annotations

import time
import zipfile
from pathlib import Path

from ..errors import ConfigError, MLCCSTError, interrupt_of, reason, require
from .config import TrainConfig
from .policy import FINAL_MODEL, TrainedPolicy, load_summary, load_trained, run_dir_of
from .results import TrainResult, versions, wrapper_stats, write_run_files

__all__ = ["TrainResult", "TrainedPolicy", "load_summary", "load_trained", "run_dir_of",
           "train"]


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
          callbacks: list | None = None, overwrite: bool = False,
          resume: bool = False, rllib=None) -> TrainResult:
    """Train PPO under ``config``; write the files of the module docstring to ``out_dir``
    (``config.backend="rllib"``: RLlib's PPO, :mod:`.rllib_backend`, same run directory).

    :param out_dir: the run directory; ``None`` writes nothing (the model stays in memory).
    :param callbacks: extra SB3 callbacks, run after the package's own (their
        ``self.training_env.venv`` is the :class:`~mlccst_env.training.adapter.SharedPolicyVecEnv`).
    :param overwrite: replace a finished run in ``out_dir`` (and discard an unfinished one);
        without it such a directory is refused (:class:`~mlccst_env.experiments.outputs.
        RunDirError`).
    :param resume: continue the unfinished run of ``out_dir`` from its last checkpoint, with
        its stored configuration (``config`` is then ignored; :mod:`.rundir`).
    :param rllib: the RLlib run's layout, a :class:`~.rllib_backend.RLlibOptions` (policies,
        env runners, cluster address); ``backend="rllib"`` only.
    """
    if not isinstance(config, TrainConfig):
        raise ConfigError(f"train takes a TrainConfig (TrainConfig(...) or "
                          f"TrainConfig.from_dict(d)), got {type(config).__name__}")
    _require_backend(config)
    if rllib is not None and config.backend != "rllib":
        raise ConfigError("RLlib options (policies, env runners, address) need backend "
                          "'rllib'")
    if rllib is not None and not _is_rllib_options(rllib):
        raise ConfigError(f"rllib takes an RLlibOptions(policies=..., num_env_runners=..., "
                          f"address=...), got {type(rllib).__name__}")
    if callbacks and config.backend != "sb3":
        raise ConfigError(f"callbacks are SB3 callbacks; backend {config.backend!r} takes "
                          f"none")
    if callbacks:
        from stable_baselines3.common.callbacks import BaseCallback

        bad = [type(c).__name__ for c in callbacks if not isinstance(c, BaseCallback)]
        if bad:
            raise ConfigError(f"callbacks must be stable-baselines3 BaseCallback objects, got "
                              f"{bad}")
    from .rundir import TrainRunDir

    rundir = None
    if out_dir is not None:
        rundir = TrainRunDir(out_dir, overwrite=overwrite, resume=resume)
        stored = rundir.open(config.to_dict())
        if stored is not None:
            config = TrainConfig.from_dict(stored)
    elif resume:
        raise ConfigError("resume needs the run directory (out_dir)")
    try:
        _require_backend(config)  # a resumed run's stored backend
        if config.backend == "rllib":
            from .rllib_backend import learn

            result = learn(config, rundir, rllib)
        elif config.backend == "torchrl":
            from .torchrl_backend import learn as learn_torchrl

            result = learn_torchrl(config, rundir)
        else:
            result = _learn(config, rundir, callbacks)
    except Exception as exc:  # a failed start leaves nothing that blocks the same out_dir
        if rundir is not None and interrupt_of(exc) is None:
            rundir.abandon()
        raise
    if rundir is not None:
        rundir.commit()
        result.files = {k: rundir.final(p) for k, p in result.files.items()}
    return result


def _is_rllib_options(v) -> bool:
    from .rllib_backend import RLlibOptions  # imports no ray

    return isinstance(v, RLlibOptions)


def _require_backend(config: TrainConfig) -> None:
    """The backend's packages, or one line naming its extra."""
    if config.backend == "rllib":
        require("ray.rllib", "rllib")
    elif config.backend == "torchrl":
        require("torchrl", "torchrl")
    else:
        require("stable_baselines3", "train")


def _load_part(part, state: dict, key: str, last, env) -> None:
    """``part.load_state(state[key])``, or an InputError naming the damaged state file."""
    from .checkpoints import damaged  # SB3's callbacks load with that module: not at import

    try:
        part.load_state(state[key])
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        env.close()
        raise damaged(last, f"its {key} state in {last[2].name} is damaged "
                            f"({type(exc).__name__}: {reason(exc)})") from None


def _learn(config: TrainConfig, rundir, extra: list | None) -> TrainResult:
    sb3 = require("stable_baselines3", "train")
    th = require("torch", "train")
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecMonitor

    from .adapter import make_vec_env
    from .callbacks import (
        LearnFromApplied,
        PenaltyRamp,
        PIDLagrangian,
        ProgressBar,
        TrainingRecorder,
    )
    from .checkpoints import Checkpointer, damaged, latest_checkpoint, read_state

    th.set_num_threads(config.torch_threads)
    out = rundir.path if rundir is not None else None
    last = latest_checkpoint(out / "checkpoints") if out is not None else None
    vec = make_vec_env(config)
    env = VecMonitor(vec)
    tb = str(out / "tb") if out is not None else None
    if last is not None:  # resume: weights, optimiser and timestep count of the checkpoint
        try:
            model = sb3.PPO.load(str(last[1]), env=env, device="cpu", tensorboard_log=tb)
            state = read_state(last[2])
        except (ValueError, KeyError, OSError, EOFError, AssertionError, RuntimeError,
                zipfile.BadZipFile, MLCCSTError) as exc:
            env.close()
            raise damaged(last, reason(exc)) from None
        model.set_random_seed(config.seed + int(model.num_timesteps))
    else:
        model = sb3.PPO("MlpPolicy", env, seed=config.seed, device="cpu", verbose=0,
                        tensorboard_log=tb, **_ppo_kwargs(config, vec.num_envs))
        if config.zero_output:  # a residual, or sub-goal offsets: start at the nominal
            from .residual import zero_output_layer

            zero_output_layer(model.policy)
        state = {}
    recorder = TrainingRecorder(vec.team_sizes)
    if "recorder" in state:
        _load_part(recorder, state, "recorder", last, env)
    callbacks: list = [recorder]
    if config.learn_from == "applied":
        callbacks.insert(0, LearnFromApplied())
    shields = vec.shields()
    if (config.penalty_ramp or config.cost_limit is not None) and shields is None:
        env.close()
        raise ConfigError("penalty_ramp and cost_limit need the env copies in this process "
                          "(num_cpus 0 or 1): they set the shields' penalty weights")
    if config.penalty_ramp:
        callbacks.append(PenaltyRamp(shields, config.correction_penalty,
                                     config.intervention_penalty,
                                     int(config.penalty_ramp * config.timesteps)))
    lagrangian = None
    if config.cost_limit is not None:
        lagrangian = PIDLagrangian(shields, config.cost_limit, config.lagrangian_gains)
        if "lagrangian" in state:
            _load_part(lagrangian, state, "lagrangian", last, env)
        callbacks.append(lagrangian)

    t0 = time.perf_counter()

    def checkpoint_state() -> dict:
        s = {"recorder": recorder.state(),
             "wall_time_s": float(state.get("wall_time_s", 0.0)) + time.perf_counter() - t0}
        if lagrangian is not None:
            s["lagrangian"] = lagrangian.state()
        return s

    if out is not None and config.checkpoint_freq:
        callbacks.append(Checkpointer(out / "checkpoints", config.checkpoint_freq,
                                      checkpoint_state))
    if config.progress:
        callbacks.append(ProgressBar(config.timesteps, recorder))
    callbacks += list(extra or [])
    start = int(model.num_timesteps)
    try:
        model.learn(total_timesteps=max(config.timesteps - start, 0),
                    callback=CallbackList(callbacks), tb_log_name="ppo", progress_bar=False,
                    reset_num_timesteps=last is None)
        wall = time.perf_counter() - t0 + float(state.get("wall_time_s", 0.0))
        shield_counts = wrapper_stats(vec)
    finally:
        env.close()
    summary = {
        "run_id": rundir.run_id if rundir is not None else None,
        "config": config.to_dict(),
        "timesteps": int(model.num_timesteps),
        "resumed_at": start if last is not None else None,
        "team_steps": int(recorder.shield["steps"]),
        "wall_time_s": wall,
        "timesteps_per_s": (model.num_timesteps - start) / (time.perf_counter() - t0)
        if model.num_timesteps > start else None,
        "num_slots": vec.num_envs,
        "team_sizes": vec.team_sizes,
        "episodes": recorder.episodes,
        "updates": recorder.updates,
        "shield": recorder.shield_summary(),
        "shield_wrappers": shield_counts,
        "lagrangian": lagrangian.history if lagrangian is not None else None,
        "versions": versions(),
    }
    files: dict = {}
    if out is not None:
        files["model"] = out / FINAL_MODEL
        model.save(str(files["model"]))
        write_run_files(out, config, summary, files, f"shield={config.shield}")
    return TrainResult(model=model, summary=summary, files=files)
