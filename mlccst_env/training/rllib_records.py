"""The RLlib backend's records: the copies' shield and episode figures gathered from the env
runners, PPO losses under SB3's names, TensorBoard scalars and the progress bar's postfix."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Shields", "collect", "drain", "log", "postfix", "shield_stats", "tb_writer",
           "update_record"]

_LOSS_KEYS = {"total_loss": "loss", "policy_loss": "policy_gradient_loss",
              "vf_loss": "value_loss", "vf_explained_var": "explained_variance",
              "mean_kl_loss": "approx_kl"}


def drain(runner) -> list[dict]:
    """Records of every copy of an env runner (none on a runner without envs)."""
    env = getattr(runner, "env", None)
    return [] if env is None else [e.unwrapped.drain() for e in env.envs]


def shield_stats(runner) -> list:
    env = getattr(runner, "env", None)
    return [] if env is None else [e.unwrapped.shield.stats for e in env.envs]


class Shields:
    """The ``shields()`` view :func:`~.ppo._wrapper_stats` sums over."""

    def __init__(self, stats: list):
        self._shields = [_StatsOnly(s) for s in stats]

    def shields(self) -> list:
        return self._shields


@dataclass
class _StatsOnly:
    stats: object


def tb_writer(out: Path | None):
    if out is None:
        return None
    try:
        from tensorboardX import SummaryWriter
    except ImportError:  # pragma: no cover - an RLlib dependency
        return None
    return SummaryWriter(str(out / "tb" / "rllib_1"))


def collect(algo, recorder: dict, timesteps: int) -> tuple[int, int]:
    """Add every copy's records since the last call to ``recorder``; returns the new
    timestep count and the number of copies. An episode's ``timesteps`` is the count when it
    ended: the one before this iteration plus its copy's robot-steps times the copies (they
    step in lockstep; exact with one copy)."""
    from .shield_totals import merge_totals

    parts = [p for r in algo.env_runner_group.foreach_env_runner(drain) for p in r]
    new = []
    for part in parts:
        merge_totals(recorder["shield"], part["shield"])
        for ep in part["episodes"]:
            steps = ep.pop("steps")
            new.append(dict(ep, timesteps=timesteps + steps * len(parts)))
    total = timesteps + sum(part["steps"] for part in parts)
    for ep in sorted(new, key=lambda e: (e["timesteps"], e["copy"])):
        recorder["episodes"].append(dict(ep, timesteps=min(ep["timesteps"], total)))
    return total, len(parts)


def postfix(recorder: dict) -> dict:
    """The progress bar's recent return and intervention rate (as the SB3 backend's)."""
    post = {"interv": f"{_fraction(recorder['shield']):.2f}"}
    if recorder["episodes"]:
        post["ret"] = f"{np.mean([e['return'] for e in recorder['episodes'][-10:]]):.1f}"
    return post


def _fraction(shield: dict) -> float:
    return shield["intervened"] / max(shield["steps"], 1)


def update_record(result: dict, modules: list[str], timesteps: int, n_updates: int) -> dict:
    """One ``updates`` entry: SB3's names (``_LOSS_KEYS``; ``entropy_loss`` = -entropy),
    averaged over the modules."""
    learners = result.get("learners", {})
    rec: dict = {"timesteps": int(timesteps), "n_updates": int(n_updates)}
    per = [learners[m] for m in modules if m in learners]
    for key, name in (*_LOSS_KEYS.items(), ("entropy", "entropy_loss")):
        values = [float(r[key]) for r in per if key in r]
        if values and not (key == "mean_kl_loss" and not any(values)):  # 0 without a KL term
            rec[name] = -float(np.mean(values)) if key == "entropy" else float(np.mean(values))
    return rec


def log(writer, recorder: dict, update: dict, timesteps: int, copies: int) -> None:
    if writer is None:
        return
    s = recorder["shield"]
    writer.add_scalar("shield/intervened_fraction", _fraction(s), timesteps)
    for key in ("fallbacks", "collisions", "disconnections"):
        writer.add_scalar(f"shield/{key}", s[key], timesteps)
    if recorder["episodes"]:
        recent = recorder["episodes"][-10 * max(copies, 1):]
        writer.add_scalar("episode/team_return_mean", np.mean([e["return"] for e in recent]),
                          timesteps)
    for key, v in update.items():
        if key not in ("timesteps", "n_updates"):
            writer.add_scalar(f"train/{key}", v, timesteps)
