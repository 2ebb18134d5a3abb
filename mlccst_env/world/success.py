"""Team success, the package's one definition (``mlccst rollout``'s ``summary.json``,
``mlccst eval``, ``benchmarks/generated_maps.py``).

The team has succeeded at step t when every robot is within :data:`SUCCESS_TOL` (1 cm) of
its task region after step t (:func:`success_regions`, :func:`success_steps`). Of an h-step
episode, :func:`success_summary` gives ``team_success`` (it holds at step h, the end) and
``first_success_step`` (the first step t <= h at which it holds, ``None`` when it never
does); :func:`success_figures` gives the same as two numbers for paired statistics, "never"
as h + 1 there (so a team that never gets there ranks last). Pure numpy functions of
positions and a scenario, without torch or training code: a property of the task, so the
env (its ``in_region`` block and arrival rewards), the escape controller, the rollout and
``mlccst_env.training.evaluate`` import them from here. :func:`region_distances` gives each
robot's distance to its region (the per-robot figure behind all of them).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SUCCESS_TOL", "region_distances", "success_figures", "success_regions",
           "success_steps", "success_summary"]

#: a robot is on its task region within this distance (m): team success (module docstring)
SUCCESS_TOL = 0.01


def success_regions(scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per subgroup the task region team success asks for: ``(sites (M, 2), radii (M,),
    discs (M,) bool)``. A circle subgroup's region is its circle (the distance is
    ``| |x - site| - r |``, as :func:`mlccst_env.metrics.task_distances`); a rendezvous
    subgroup's is the disc its robots pack into around the site under the shield
    (:func:`mlccst_env.world.tasks.task_configuration`: a triangular lattice of spacing
    ``CLUSTER_SPACING r_safe``), radius its farthest lattice point (the distance is
    ``max(0, |x - site| - radius)``): two robots ``r_safe`` apart can never both be within
    1 cm of a point."""
    from .tasks import Behavior, task_configuration

    groups = np.asarray(scenario.groups)
    sites = np.array(scenario.sites, dtype=float)  # own writable copies: the kernels' types
    radii = np.array(scenario.radii, dtype=float)
    discs = np.array([sub.behavior is Behavior.RENDEZVOUS for sub in scenario.subgroups])
    if discs.any():
        packed = task_configuration(scenario, np.zeros((len(groups), 2)))
        for g in np.flatnonzero(discs).tolist():
            radii[g] = float(np.linalg.norm(packed[groups == g] - sites[g], axis=1).max())
    return sites, radii, discs


def region_distances(x: np.ndarray, groups: np.ndarray, regions: tuple) -> np.ndarray:
    """Distance (..., N) of robots ``x`` (..., N, 2) with subgroup labels ``groups`` (N,) to
    their task regions ``regions`` (:func:`success_regions`): ``| |x - site| - r |`` for a
    circle, ``max(0, |x - site| - radius)`` for a rendezvous subgroup's disc."""
    sites, radii, discs = regions
    g = np.asarray(groups)
    r = np.linalg.norm(np.asarray(x, dtype=float) - sites[g], axis=-1)
    return np.where(discs[g], np.maximum(r - radii[g], 0.0), np.abs(r - radii[g]))


def success_steps(positions: np.ndarray, scenario, tol: float = SUCCESS_TOL) -> np.ndarray:
    """Per step t = 1..T (the positions (T+1, N, 2) after each step): whether every robot
    is within ``tol`` of its task region (:func:`success_regions`), bool (T,)."""
    x = np.asarray(positions, dtype=float)[1:]
    d = region_distances(x, scenario.groups, success_regions(scenario))
    return np.all(d <= tol, axis=-1)


def success_figures(success: np.ndarray, horizon: int) -> tuple[float, float]:
    """``(team_success, first_success_step)`` of an h-step episode from
    :func:`success_steps` as numbers for paired statistics (module docstring): 1.0 when the
    team holds at step h, else 0.0; the first step t <= h at which it holds, else h + 1."""
    h = int(horizon)
    hit = np.flatnonzero(np.asarray(success[:h], dtype=bool))
    return float(bool(h and success[h - 1])), float(hit[0] + 1 if len(hit) else h + 1)


def success_summary(success: np.ndarray, horizon: int) -> dict:
    """Team success of an h-step episode as a summary reports it (module docstring):
    ``{"team_success": bool, "first_success_step": int or None}``, ``None`` meaning the
    team never got there within h steps."""
    at_end, first = success_figures(success, horizon)
    return {"team_success": bool(at_end),
            "first_success_step": int(first) if first <= int(horizon) else None}
