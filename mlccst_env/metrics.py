"""Evaluation metrics (pure functions over arrays), as plotted in the paper's Figs. 3 and 4.

- ``D_min`` to robots: :func:`min_robot_distance`; to obstacles: :func:`min_obstacle_distance`
  (exact point-to-polygon distance, not to the boundary samples);
- ``D_ave`` to the target region: :func:`task_distance` (rendezvous: ``|x_i - site|``; circle:
  ``| |x_i - site| - r |``, the distance to the circle itself, not to the robot's slot);
- algebraic LOS connectivity lambda_2: :func:`lambda2`, :func:`subgroup_lambda2`;
- average control perturbation ``(1/N) sum_i |u_i - u_hat_i|^2``: :func:`control_perturbation`.

Team success (every robot within 1 cm of its task region) is defined once in
:mod:`mlccst_env.world.success`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import graph
from .geometry import GEOM_TOL, Obstacles, as_points

__all__ = [
    "collided_robots",
    "is_collision",
    "control_perturbation",
    "deviation_per_robot",
    "lambda2",
    "min_obstacle_distance",
    "min_robot_distance",
    "subgroup_lambda2",
    "task_distance",
    "task_distances",
]


def min_robot_distance(x: np.ndarray) -> float:
    """Smallest pairwise distance among positions (N, 2) (inf for N < 2); k-d tree query."""
    x = as_points(x, "x")
    if len(x) < 2:
        return float("inf")
    d, _ = cKDTree(x).query(x, k=2)
    return float(d[:, 1].min())


def min_obstacle_distance(x: np.ndarray, obstacles: Obstacles) -> float:
    """Smallest exact distance from positions (N, 2) to the obstacles (0 inside; inf if none)."""
    x = as_points(x, "x")
    if obstacles.num_polygons == 0 or len(x) == 0:
        return float("inf")
    return float(obstacles.distance(x).min())


def task_distances(x: np.ndarray, scenario) -> np.ndarray:
    """Distance (N,) of each robot to its subgroup's task region (module docstring)."""
    x = as_points(x, "x", scenario.num_robots)
    g = scenario.groups
    r = np.linalg.norm(x - scenario.sites[g], axis=1)
    return np.abs(r - scenario.radii[g])


def task_distance(x: np.ndarray, scenario, per_subgroup: bool = False,
                  distances: np.ndarray | None = None):
    """Average distance to the task region: a float, or (M,) per subgroup if asked
    (``distances``: :func:`task_distances` of ``x`` when already computed)."""
    d = task_distances(x, scenario) if distances is None else distances
    if not per_subgroup:
        return float(d.mean())
    g = scenario.groups
    return np.bincount(g, weights=d, minlength=scenario.num_subgroups) / np.bincount(
        g, minlength=scenario.num_subgroups
    )


def lambda2(x: np.ndarray, obstacles: Obstacles, r_comm: float, edges=None) -> float:
    """lambda_2 of the LOS graph's Laplacian (0 exactly when disconnected)."""
    x = as_points(x, "x")
    e = graph.los_edges(x, obstacles, r_comm) if edges is None else edges
    return graph.algebraic_connectivity(len(x), e)


def subgroup_lambda2(x: np.ndarray, groups: np.ndarray, obstacles: Obstacles, r_comm: float,
                     edges=None) -> np.ndarray:
    """lambda_2 (M,) of each subgroup's induced LOS subgraph."""
    x = as_points(x, "x")
    e = graph.los_edges(x, obstacles, r_comm) if edges is None else edges
    return graph.subgroup_connectivity(groups, e)[1]


def deviation_per_robot(u: np.ndarray, u_hat: np.ndarray) -> np.ndarray:
    """``|u_i - u_hat_i|^2`` (N,) for controls (N, 2) (no validation: a hot-path helper)."""
    return ((u - u_hat) ** 2).sum(1)


def control_perturbation(u: np.ndarray, u_hat: np.ndarray) -> float:
    """The paper's average control perturbation ``(1/N) sum_i |u_i - u_hat_i|^2`` (N, 2)."""
    u = as_points(u, "u")
    u_hat = as_points(u_hat, "u_hat", len(u))
    return float(deviation_per_robot(u, u_hat).mean()) if len(u) else 0.0


def collided_robots(x: np.ndarray, obstacles: Obstacles, limits) -> np.ndarray:
    """Bool (N,): robots closer than ``limits.r_safe`` to another robot or than
    ``limits.r_obs`` to an obstacle (beyond :data:`~mlccst_env.geometry.GEOM_TOL`, as
    :func:`is_collision`), for bodies ``x`` (N, 2)."""
    x = as_points(x, "x")
    out = np.zeros(len(x), dtype=bool)
    if len(x) >= 2:
        pairs = cKDTree(x).query_pairs(limits.r_safe - GEOM_TOL, output_type="ndarray")
        out[pairs.ravel()] = True
    if obstacles.num_polygons and len(x):
        out |= obstacles.distance(x, cap=limits.r_obs) < limits.r_obs - GEOM_TOL
    return out


def is_collision(min_robot: float, min_obstacle: float, limits) -> bool:
    """True when robots are closer than ``limits.r_safe`` or an obstacle than ``limits.r_obs``
    (beyond :data:`~mlccst_env.geometry.GEOM_TOL`); the one definition the wrapper,
    experiments and training share."""
    return bool(min_robot < limits.r_safe - GEOM_TOL
                or min_obstacle < limits.r_obs - GEOM_TOL)
