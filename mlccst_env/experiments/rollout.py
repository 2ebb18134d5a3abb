"""One shielded episode with per-step metrics: :func:`run_rollout`.

Per step t = 1..T (the state *after* step t, the controls *of* step t) the record holds the
paper's metrics (:data:`METRIC_COLUMNS`): D_min to robots and to obstacles, D_ave to the task
region, lambda_2 of the LOS graph (global, and the minimum over subgroups), the average control
perturbation ``(1/N) sum_i |u_i - u_hat_i|^2``, the filter's wall time and QP status. The
summary's aggregates add team success as :mod:`.success` defines it, once for the
package: ``team_success`` (every robot within 1 cm of its task region after the last step)
and ``first_success_step`` (the first step it held; ``None``, JSON ``null``: never).
"""

from __future__ import annotations

import math
import platform
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .._version import __version__
from ..errors import ConfigError, InputError
from ..los_coordination_v2 import parallel_env
from ..metrics import is_collision
from ..shield.report import FALLBACK_STATUSES
from ..world.success import success_steps, success_summary
from ..wrappers import MLCCSTShield
from .config import RolloutConfig
from .media import Skipped, plan_media
from .outputs import Staging, new_run_id
from .records import atomic_path, write_csv, write_json
from .workers import check_signals

__all__ = ["METRICS_CSV_COLUMNS", "METRIC_COLUMNS", "TIMING_KEYS", "RolloutResult", "comparable",
           "run_rollout", "simulate", "summarize"]

METRIC_COLUMNS = (
    "step", "min_robot_distance", "min_obstacle_distance", "task_distance", "lambda2",
    "min_subgroup_lambda2", "connected", "subgroups_connected", "perturbation", "filter_ms",
    "status", "intervened", "num_enforced", "rows_kept", "rows_total", "backtracks", "collision",
)
#: columns of ``metrics.csv``: the per-step metrics plus the run id (the same in every row)
METRICS_CSV_COLUMNS = (*METRIC_COLUMNS, "run_id")
#: summary keys that depend on the machine (wall clock), excluded from rerun comparisons
TIMING_KEYS = ("mean_filter_ms", "max_filter_ms", "p95_filter_ms", "filter_warmup_ms",
               "wall_time_s")


@dataclass
class RolloutResult:
    """What :func:`run_rollout` returns.

    :ivar config: the :class:`RolloutConfig` that was run.
    :ivar records: one dict per step (keys :data:`METRIC_COLUMNS`).
    :ivar summary: the aggregates (see :func:`summarize`) plus ``config`` and versions.
    :ivar paths: files written, by kind (``metrics``, ``summary``, ``trajectory``, ``gif``,
        ``mp4``, ``snapshot_t0001``, ...); empty without ``out_dir``.
    :ivar trajectory: the arrays of docs/design.md, "trajectory.npz" (always kept in memory).
    :ivar skipped: outputs left out for a missing optional extra (:class:`~.media.Skipped`).
    """

    config: RolloutConfig
    records: list[dict]
    summary: dict
    paths: dict[str, Path] = field(default_factory=dict)
    trajectory: dict[str, np.ndarray] = field(default_factory=dict)
    skipped: list[Skipped] = field(default_factory=list)

    @property
    def run_id(self) -> str:
        return self.summary["run_id"]


def _actions(policy, env, obs: dict, agents: list[str]) -> dict:
    """The nominal action dict from a scripted policy (``team_action``, m/s, converted with
    ``env.velocity_to_action``) or an SB3-style one (``predict``: env actions)."""
    if hasattr(policy, "team_action"):
        return env.velocity_to_action(policy.team_action(env.world))
    batch = np.stack([np.asarray(obs[a], dtype=np.float32) for a in agents])
    out = policy.predict(batch, deterministic=True)
    if not (isinstance(out, tuple) and len(out) == 2):
        raise InputError(f"{type(policy).__name__}.predict must return (actions, state) as "
                         f"SB3's predict does, got {type(out).__name__}")
    act = np.asarray(out[0], dtype=float)
    want = (len(agents), env.action_dim)
    if act.size != want[0] * want[1]:
        raise InputError(f"{type(policy).__name__}.predict returned actions of shape "
                         f"{act.shape} for {want[0]} observations; the env takes {want}")
    act = act.reshape(want)
    return {a: act[i] for i, a in enumerate(agents)}


def _check_policy_observation(policy, env) -> None:
    """A learned policy whose observation or action size differs from the env's: one clear
    error."""
    if policy is None:  # the scripted controller config.policy names
        return
    if not (hasattr(policy, "team_action") or callable(getattr(policy, "predict", None))):
        what = repr(policy) if isinstance(policy, str) else type(policy).__name__
        raise ConfigError(f"policy must have team_action(world) (a scripted policy) or "
                          f"predict(obs) (an SB3-style one), got {what} (a scripted "
                          f"controller by name: RolloutConfig(policy=...))")
    model = getattr(policy, "model", policy)
    shape = getattr(getattr(model, "observation_space", None), "shape", None)
    if hasattr(policy, "team_action") or shape is None:
        return
    want = env.observation_space(env.possible_agents[0]).shape
    if tuple(shape) != tuple(want):
        raise ConfigError(
            f"the policy observes {tuple(shape)} but the env gives {tuple(want)}; a policy "
            f"trained with observation options (held_edges, correction) carries them as "
            f"env_options (TrainedPolicy(model, env_options=...), or load it from its run "
            f"directory)")
    act = getattr(getattr(model, "action_space", None), "shape", None)
    if act is not None and tuple(act)[-1:] != (env.action_dim,):
        raise ConfigError(
            f"the policy acts with {tuple(act)[-1]} entries per robot but the env takes "
            f"{env.action_dim}; a policy trained with escape_trigger carries it as an env "
            f"option (load it from its run directory)")


def run_rollout(config: RolloutConfig, policy=None, out_dir=None, progress: bool = True,
                overwrite: bool = False, env_options: dict | None = None) -> RolloutResult:
    """Run one episode of ``config`` and (with ``out_dir``) write its files.

    :param config: the :class:`RolloutConfig` (scenario, N, method, dynamics, steps, seed,
        shield parameters, output options).
    :param policy: the nominal controller. Either an object with ``team_action(world) ->
        (N, 2)`` (scripted, e.g. :class:`~mlccst_env.agents.TaskPolicy`), or an SB3-style
        model with ``predict(observations, deterministic=True) -> (actions, state)`` that
        takes the stacked agent observations (N, obs_dim) float32, in ``possible_agents``
        order, and returns (N, 2) env actions (``los_coordination_v2``: ``[-1, 1]``, times
        u_max m/s; clipped to the action box by the env), like a trained SB3 policy or the
        package policies' ``predict``. Default: the scripted controller ``config.policy`` names
        (``TaskPolicy(scenario)`` or ``EscapePolicy(scenario)``). ``team_action``
        (m/s) wins when both exist. A policy's ``env_options`` dict (a
        :class:`~mlccst_env.training.TrainedPolicy` trained with ``held_edges``) is passed to
        the env, so it gets the observation it was trained on.
    :param out_dir: the run directory: ``metrics.csv``, ``summary.json``, ``run.json``,
        ``trajectory.npz`` (``config.save_trajectory``), ``rollout.gif`` / ``.mp4``
        (``config.animation``; skipped with a note without the ``viz`` extra),
        ``snapshot_tNNNN.png`` (``config.snapshots``). All or nothing: the run is built in a
        hidden sibling and swapped in complete (:mod:`.outputs`). ``None``: write nothing,
        compute everything.
    :param progress: show a tqdm progress bar over the steps.
    :param overwrite: replace a run already in ``out_dir`` (else that is refused); a
        directory with foreign files is refused regardless.
    :param env_options: keyword arguments of the env beyond the config (observation blocks,
        v1's ``slots="even"``, ...); default: the policy's ``env_options`` (none: ``{}``).
    :returns: :class:`RolloutResult` (records, summary, paths, trajectory arrays).
    :raises ~mlccst_env.errors.MLCCSTError: bad configuration (unknown method, scenario,
        parameter, N too small), an ``out_dir`` holding another run (:class:`~.outputs.
        RunDirError`), snapshots without the ``viz`` extra, a disk error naming the file
        (:class:`~.records.OutputError`); never for an infeasible QP (a recorded fallback).
    """
    if not isinstance(config, RolloutConfig):
        raise ConfigError(f"run_rollout takes a RolloutConfig (RolloutConfig(...) or "
                          f"RolloutConfig.from_dict(d)), got {type(config).__name__}")
    if out_dir is None:
        return simulate(config, policy, None, new_run_id(), False, progress,
                        env_options=env_options)
    animation, skipped = plan_media(config)
    with Staging(out_dir, "rollout", overwrite) as st:
        res = simulate(config, policy, st.path, st.run_id, animation, progress, skipped,
                       env_options=env_options)
        st.commit()
    res.paths = {k: st.final(p) for k, p in res.paths.items()}
    return res


def simulate(config: RolloutConfig, policy, out: Path | None, run_id: str, animation: bool,
             progress: bool = True, skipped: list[Skipped] | None = None,
             env_options: dict | None = None) -> RolloutResult:
    """The episode behind :func:`run_rollout`, writing straight into ``out`` (a staging dir
    the caller owns; ``None``: nothing) with ``run_id`` in every file; ``animation`` as
    decided by :func:`~.media.plan_media`."""
    from tqdm.auto import tqdm

    limit_overrides, knobs = config.split_params()
    if env_options is None:
        env_options = getattr(policy, "env_options", {})
    env = parallel_env(scenario=config.scenario, num_robots=config.num_robots,
                       dynamics=config.dynamics, max_cycles=config.steps, params=limit_overrides,
                       **env_options)
    shield = MLCCSTShield(env, method=config.method, **knobs)
    base = env.unwrapped
    limits = base.limits
    _check_policy_observation(policy, base)
    obs, _ = shield.reset(seed=config.seed)
    scenario, world = base.scenario, base.world  # after reset: "random" draws the map there
    if policy is None:
        from ..agents import EscapePolicy, TaskPolicy

        cls = EscapePolicy if config.policy == "escape" else TaskPolicy
        policy = cls(scenario, base.obs_layout)
    agents = list(base.possible_agents)
    n, steps = len(agents), config.steps
    skipped = list(skipped or [])

    media = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if animation or config.snapshots:
            from .media import MediaWriter

            media = MediaWriter(scenario, config, out, animation=animation)
            media.observe(world, None, 0)

    positions = np.empty((steps + 1, n, 2))
    positions[0] = world.positions
    headings = np.empty((steps + 1, n))
    headings[0] = world.headings
    bodies = np.empty((steps + 1, n, 2))
    bodies[0] = world.bodies
    nominal = np.empty((steps, n, 2))
    applied = np.empty((steps, n, 2))
    tree = np.full((steps, max(n - 1, 0), 2), -1, dtype=np.int64)
    records: list[dict] = []
    start = time.perf_counter()
    bar = tqdm(total=steps, disable=not progress, unit="step", leave=False,
               desc=f"{config.method} N={n} seed={config.seed}")
    try:
        for t in range(1, steps + 1):
            check_signals()  # a signal whose exception a finaliser swallowed (workers.py)
            obs, _, _, _, _ = shield.step(_actions(policy, base, obs, agents))
            rep = shield.last_report
            if rep is None:  # pragma: no cover - MLCCSTShield.step() always sets it
                raise RuntimeError("MLCCSTShield.step() left no report")
            nominal[t - 1], applied[t - 1] = shield.last_nominal, shield.last_applied
            edges = rep.edges if config.method != "none" else np.zeros((0, 2), dtype=np.int64)
            tree[t - 1, : len(edges)] = edges[: n - 1]
            positions[t], headings[t], bodies[t] = world.positions, world.headings, world.bodies
            records.append(_record(t, world, rep, limits, len(edges)))
            if media is not None:
                media.observe(world, edges, t)
            bar.update(1)
    finally:
        bar.close()
        if media is not None:
            media.close_figure()
    wall = time.perf_counter() - start

    obstacles = scenario.obstacles
    trajectory = {
        "positions": positions, "headings": headings, "bodies": bodies,
        "nominal": nominal, "applied": applied,
        "groups": np.asarray(scenario.groups, dtype=np.int64), "tree_edges": tree,
        "obstacle_vertices": np.asarray(obstacles.vertices, dtype=float),
        "obstacle_offsets": np.asarray(obstacles.offsets, dtype=np.int64),
        "r_comm": np.float64(limits.r_comm), "r_safe": np.float64(limits.r_safe),
        "r_obs": np.float64(limits.r_obs), "dt": np.float64(limits.dt),
    }
    summary = {
        "run_id": run_id,
        "config": config.to_dict(),
        "scenario_name": scenario.name,
        "num_robots": n,
        "limits": limits.to_dict(),
        "shield_params": shield.params.to_dict(),
        "versions": _versions(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "aggregates": dict(summarize(records), wall_time_s=wall,
                           status_counts=dict(shield.stats.status_counts),
                           **success_summary(success_steps(positions, scenario), steps)),
    }
    paths: dict[str, Path] = {}
    if out is not None:
        paths["metrics"] = write_csv(out / "metrics.csv",
                                     ({**r, "run_id": run_id} for r in records),
                                     METRICS_CSV_COLUMNS)
        if config.save_trajectory:
            paths["trajectory"] = out / "trajectory.npz"
            with atomic_path(paths["trajectory"]) as tmp:
                np.savez_compressed(tmp, **trajectory, run_id=np.array(run_id))
        if media is not None:
            paths.update(media.finish())
        summary["files"] = {k: p.name for k, p in paths.items()}
        summary["skipped"] = [s.file for s in skipped]
        paths["summary"] = write_json(out / "summary.json", summary)
    return RolloutResult(config, records, summary, paths, trajectory, skipped)


def _record(t, world, rep, limits, num_enforced) -> dict:
    c = world.connectivity()
    collision = is_collision(c.min_robot_distance, c.min_obstacle_distance, limits)
    return {
        "step": t,
        "min_robot_distance": c.min_robot_distance,
        "min_obstacle_distance": c.min_obstacle_distance,
        "task_distance": world.task_distance(),
        "lambda2": c.lambda2,
        "min_subgroup_lambda2": float(min(c.subgroup_lambda2)),
        "connected": bool(c.connected),
        "subgroups_connected": bool(all(c.subgroup_connected)),
        "perturbation": rep.deviation,
        "filter_ms": 1e3 * rep.time_total,
        "status": rep.status,
        "intervened": bool(rep.intervened),
        "num_enforced": int(num_enforced),
        "rows_kept": int(rep.rows_kept),
        "rows_total": int(rep.rows_total),
        "backtracks": int(rep.backtracks),
        "collision": bool(collision),
    }


def summarize(records: list[dict]) -> dict:
    """Aggregates of per-step records (means, minima, counts); see the README table. The
    first step's filter call carries the compile / warm-up of the compiled paths (about
    160 ms, against well under a millisecond after it): it is ``filter_warmup_ms``, and the
    mean, p95 and max filter times are of the steps after it (of the one step when there
    is only one)."""
    if not records:
        return {"steps": 0}

    def col(k):
        return np.array([r[k] for r in records], dtype=float)

    ms = col("filter_ms")
    warmup, ms = float(ms[0]), (ms[1:] if len(ms) > 1 else ms)
    conn, sub = col("connected").astype(bool), col("subgroups_connected").astype(bool)
    statuses = [r["status"] for r in records]
    return {
        "steps": len(records),
        "mean_filter_ms": float(ms.mean()),
        "p95_filter_ms": float(np.percentile(ms, 95)),
        "max_filter_ms": float(ms.max()),
        "filter_warmup_ms": warmup,
        "min_robot_distance": float(col("min_robot_distance").min()),
        "min_obstacle_distance": float(col("min_obstacle_distance").min()),
        "final_task_distance": float(records[-1]["task_distance"]),
        "mean_task_distance": float(col("task_distance").mean()),
        "min_lambda2": float(col("lambda2").min()),
        "mean_lambda2": float(col("lambda2").mean()),
        "min_subgroup_lambda2": float(col("min_subgroup_lambda2").min()),
        "mean_perturbation": float(col("perturbation").mean()),
        "total_perturbation": float(col("perturbation").sum()),
        "disconnected_steps": int(np.sum(~(conn & sub))),
        "globally_disconnected_steps": int(np.sum(~conn)),
        "subgroup_disconnected_steps": int(np.sum(~sub)),
        "collision_steps": int(col("collision").sum()),
        "fallbacks": int(sum(s in FALLBACK_STATUSES for s in statuses)),
        "intervened_steps": int(col("intervened").sum()),
        "backtracks": int(col("backtracks").sum()),
    }


def _versions() -> dict:
    import numpy
    import scipy

    out = {"mlccst_env": __version__, "python": platform.python_version(),
           "numpy": numpy.__version__, "scipy": scipy.__version__}
    for mod in ("qpsolvers", "daqp", "clarabel", "proxsuite"):
        try:
            out[mod] = __import__(mod).__version__
        except (ImportError, AttributeError):
            pass
    return out


def comparable(summary: dict) -> dict:
    """The aggregates of a summary without the wall-clock entries (for rerun checks)."""
    agg = dict(summary["aggregates"])
    for k in TIMING_KEYS:
        agg.pop(k, None)
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in agg.items()}
