"""One trial of a sweep: :class:`TrialSpec` (its settings and grid key) and the pure
:func:`run_trial` that any executor runs (worker processes, Ray tasks, in-process), apart
from the sweep that schedules them (:mod:`.scale`) and the backends (:mod:`.ray_backend`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from ..errors import interrupt_of
from .config import RolloutConfig

__all__ = ["TrialSpec", "run_trial"]


@dataclass(frozen=True)
class TrialSpec:
    """One trial of a sweep: the rollout settings (no output files) and its grid key."""

    size: int
    seed: int
    method: str
    scenario: str = "paper"
    steps: int = 1500
    dynamics: str = "single_integrator"
    params: dict = field(default_factory=dict)

    @property
    def key(self) -> tuple[int, int, str]:
        return (int(self.size), int(self.seed), str(self.method))

    def rollout_config(self) -> RolloutConfig:
        return RolloutConfig(scenario=self.scenario, num_robots=self.size, method=self.method,
                             dynamics=self.dynamics, steps=self.steps, seed=self.seed,
                             params=dict(self.params), animation=False)


def run_trial(spec: TrialSpec) -> dict:
    """Run one trial and return its ``scale.csv`` row; never raises for a failing trial.

    Pure: the result depends only on ``spec`` (apart from the timing columns). An exception
    inside the rollout gives ``status="failed"`` with a one-line ``error``.
    """
    from .rollout import run_rollout

    row = {"size": spec.size, "seed": spec.seed, "method": spec.method, "steps": spec.steps,
           "status": "ok", "error": ""}
    start = time.perf_counter()
    try:
        res = run_rollout(spec.rollout_config(), out_dir=None, progress=False)
    except Exception as exc:  # noqa: BLE001 - a trial's failure is data, recorded in the row
        interrupt = interrupt_of(exc)
        if interrupt is not None:  # a signal, not a failure of the trial
            raise interrupt from None
        msg = " ".join(str(exc).split())
        row.update(status="failed", error=f"{type(exc).__name__}: {msg}"[:500],
                   wall_time_s=time.perf_counter() - start)
        return row
    agg = res.summary["aggregates"]
    row.update(
        mean_filter_ms=agg["mean_filter_ms"], max_filter_ms=agg["max_filter_ms"],
        min_robot_distance=agg["min_robot_distance"],
        min_obstacle_distance=agg["min_obstacle_distance"],
        final_task_distance=agg["final_task_distance"], min_lambda2=agg["min_lambda2"],
        mean_lambda2=agg["mean_lambda2"],
        disconnected_fraction=agg["disconnected_steps"] / max(agg["steps"], 1),
        mean_perturbation=agg["mean_perturbation"], fallbacks=agg["fallbacks"],
        collisions=agg["collision_steps"], wall_time_s=time.perf_counter() - start,
    )
    return row
