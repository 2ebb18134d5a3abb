"""Adversarial nominal commands for testing a safety filter (not task policies).

Every robot at full speed, in the direction that most tempts a violation:

- :class:`TowardObstaclesPolicy` - straight at the nearest obstacle (boundary point);
- :class:`ScatterPolicy` - each subgroup in its own direction (angle ``2 pi g / M +
  offset``), pulling subgroups apart and the team out of range;
- :class:`RandomHeadingPolicy` - a random direction per robot, redrawn every ``hold`` steps
  (seeded).

With them behind the shield, no robot body may come closer than r_safe to another or r_obs to
an obstacle, and no enforced edge may leave range or lose LOS (``tests/test_adversarial.py``).
"""

from __future__ import annotations

import numpy as np

from .base import Policy

__all__ = ["RandomHeadingPolicy", "ScatterPolicy", "TowardObstaclesPolicy"]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(n > 1e-12, v / np.maximum(n, 1e-12), 0.0)


class TowardObstaclesPolicy(Policy):
    """Full speed at the nearest obstacle boundary point (the workspace centre without any)."""

    def team_action(self, world) -> np.ndarray:
        x = world.bodies
        if world.obstacles.num_polygons == 0:
            return self.u_max * _unit(world.workspace.mean(0) - x)
        return self.u_max * _unit(world.obstacles.nearest_boundary_point(x) - x)

    def _act_obs(self, obs):
        pts = self.layout.split(obs)["obstacle_points"]  # nearest first: (dx, dy, valid)
        return self.u_max * _unit(pts[:, 0, :2] * pts[:, 0, 2:3])


class ScatterPolicy(Policy):
    """Each subgroup g at full speed along angle ``2 pi g / M + offset``."""

    def __init__(self, scenario, layout=None, offset: float = 0.0, *,
                 action_scale: str = "unit"):
        super().__init__(scenario, layout, action_scale=action_scale)
        m = scenario.num_subgroups
        ang = 2 * np.pi * np.arange(m) / m + offset
        self.directions = self.u_max * np.stack([np.cos(ang), np.sin(ang)], axis=1)

    def team_action(self, world) -> np.ndarray:
        return self.directions[world.groups].copy()

    def _act_obs(self, obs):
        return self.directions[np.argmax(self.layout.split(obs)["subgroup"], axis=1)]


class RandomHeadingPolicy(Policy):
    """Full speed in a random direction per robot, redrawn every ``hold`` calls (seeded)."""

    def __init__(self, scenario, layout=None, seed: int | None = None, hold: int = 10, *,
                 action_scale: str = "unit"):
        super().__init__(scenario, layout, action_scale=action_scale)
        self.rng = np.random.default_rng(seed)
        self.hold = int(hold)
        self._calls = 0
        self._dirs: np.ndarray | None = None

    def _directions(self, n: int) -> np.ndarray:
        if self._dirs is None or len(self._dirs) != n or self._calls % self.hold == 0:
            ang = self.rng.uniform(-np.pi, np.pi, n)
            self._dirs = self.u_max * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        self._calls += 1
        return self._dirs.copy()

    def team_action(self, world) -> np.ndarray:
        return self._directions(world.num_robots)

    def _act_obs(self, obs):
        return self._directions(len(obs))
