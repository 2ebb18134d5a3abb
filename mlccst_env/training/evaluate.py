"""Evaluate a trained policy against the scripted nominal policy: :func:`evaluate`.

Both policies are rolled out through :func:`mlccst_env.experiments.run_rollout` (the code
behind ``mlccst rollout``: same per-step metrics, ``summary.json``, GIF) on the same seeds,
scenario, team size, dynamics and shield as the training run, so the only difference is the
nominal controller.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import TrainConfig
from .ppo import FINAL_MODEL, TrainedPolicy, load_summary

__all__ = ["COMPARE_KEYS", "evaluate", "format_table", "scripted_return"]

#: aggregates of ``run_rollout`` compared (lower is better except lambda2)
COMPARE_KEYS = ("final_task_distance", "mean_task_distance", "disconnected_steps",
                "collision_steps", "fallbacks", "intervened_steps", "mean_perturbation",
                "min_lambda2")


def evaluate(model: str | Path, seeds=(100, 101, 102), steps: int | None = None,
             shield: str | None = None, out_dir: str | Path | None = None,
             animation: bool = True, progress: bool = True, overwrite: bool = False,
             num_robots: int | None = None) -> dict:
    """Roll out the trained model and the scripted policy on ``seeds``; return the comparison.

    :param model: a model file (``final_model.zip``, a checkpoint) or the run directory.
    :param seeds: start-state seeds (default 100-102: not the training seeds 0, 1, ...).
    :param steps: episode length (default: the training ``max_cycles``).
    :param shield: shield method (default: the training one).
    :param num_robots: team size (default: the training one). The policy is shared by all
        robots and its observation does not depend on N, so a model trained at N = 8 drives a
        team of 16 as is (``docs/training.md`` reports how it transfers).
    :param out_dir: where the rollouts go (``trained_seed<S>/``, ``scripted_seed<S>/``,
        ``eval_summary.json``); ``None`` writes nothing.
    :param animation: write ``rollout.gif`` for the first seed of each policy.
    :param overwrite: replace the rollouts of an earlier evaluation in ``out_dir`` (without it
        a used rollout folder is refused, as for ``mlccst rollout``).
    :returns: ``{"config", "seeds", "per_seed": [...], "mean": {policy: {key: value}}}``.
    """
    from ..experiments import RolloutConfig, run_rollout

    path = Path(model)
    model_path = path / FINAL_MODEL if path.is_dir() else path
    config = TrainConfig.from_dict(load_summary(path)["config"])
    method = shield or config.shield
    base = RolloutConfig(scenario=config.scenario, num_robots=num_robots or config.num_robots,
                         method=method, dynamics=config.dynamics,
                         steps=int(steps or config.max_cycles), params=dict(config.params))
    policies = {"trained": TrainedPolicy(model_path, env_options=config.observation_options()),
                "scripted": None}
    out = Path(out_dir) if out_dir is not None else None
    per_seed = []
    for k, seed in enumerate(seeds):
        cfg = base.replace(seed=int(seed), animation=bool(animation and k == 0))
        for name, policy in policies.items():
            sub = out / f"{name}_seed{seed}" if out is not None else None
            res = run_rollout(cfg, policy=policy, out_dir=sub, progress=progress,
                              overwrite=overwrite)
            agg = res.summary["aggregates"]
            per_seed.append({"policy": name, "seed": int(seed),
                             **{key: agg.get(key) for key in COMPARE_KEYS}})
    mean = {name: {key: float(np.mean([r[key] for r in per_seed if r["policy"] == name]))
                   for key in COMPARE_KEYS} for name in policies}
    result = {"model": str(model_path), "rollout_config": base.to_dict(), "method": method,
              "seeds": [int(s) for s in seeds], "per_seed": per_seed, "mean": mean}
    if out is not None:
        from ..experiments.records import write_json, write_text

        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "eval_summary.json", result)
        write_text(out / "comparison.md", format_table(result) + "\n")
    return result


def scripted_return(config: TrainConfig, seeds=(0, 1, 2)) -> float:
    """Per-robot episode return of the scripted :class:`~mlccst_env.agents.TaskPolicy` in the
    training env of ``config`` (same shield, episode length and rewards), mean over ``seeds``:
    the reference line of the learning curve."""
    from ..agents import TaskPolicy
    from .adapter import make_parallel_env

    returns = []
    for seed in seeds:
        env = make_parallel_env(config).shield
        obs, _ = env.reset(seed=int(seed))
        base = env.unwrapped
        policy = TaskPolicy(base.scenario, base.obs_layout)
        total = 0.0
        while env.agents:
            u = policy.team_action(base.world)  # m/s -> the env's actions
            obs, rew, _, _, _ = env.step(base.velocity_to_action(u))
            total += float(np.mean(list(rew.values())))
        returns.append(total)
    return float(np.mean(returns))


def format_table(result: dict) -> str:
    """Markdown table: one row per policy (mean over seeds), one column per compared key."""
    head = "| policy | " + " | ".join(COMPARE_KEYS) + " |"
    rule = "|---|" + "---:|" * len(COMPARE_KEYS)
    rows = [head, rule]
    for name, vals in result["mean"].items():
        cells = [f"{vals[k]:.4g}" for k in COMPARE_KEYS]
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)
