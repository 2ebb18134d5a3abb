"""Fixed-size per-robot observations, built for the whole team at once (one compiled call).

Layout (``obs_dim = 6 + M + 5 K + 3 K_o``; the env's class docstring has the table):

=====================  =====  ===========================================================
slice                  size   content
=====================  =====  ===========================================================
``position``           2      own position (m, world frame)
``subgroup``           M      one-hot subgroup label
``target``             2      vector to the own task target (site, or circle slot) (m)
``waypoint``           2      vector to the next navigation waypoint (= target if in sight)
``neighbours``         5 K    K nearest robots, nearest first, each (dx, dy, valid,
                              same_subgroup, los); padded rows are all zero
``obstacle_points``    3 K_o  K_o nearest obstacle boundary samples, each (dx, dy, valid)
=====================  =====  ===========================================================

Relative vectors are ``other - own``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ObservationLayout", "build_observations"]


@dataclass(frozen=True)
class ObservationLayout:
    """Slices of the per-robot observation vector for M subgroups, K robots, K_o points."""

    num_subgroups: int
    neighbours: int = 6
    obstacle_points: int = 4

    @property
    def dim(self) -> int:
        return 6 + self.num_subgroups + 5 * self.neighbours + 3 * self.obstacle_points

    def _start(self, name: str) -> int:
        m, k = self.num_subgroups, self.neighbours
        return {"position": 0, "subgroup": 2, "target": 2 + m, "waypoint": 4 + m,
                "neighbours": 6 + m, "obstacle_points": 6 + m + 5 * k}[name]

    def slice(self, name: str) -> slice:
        size = {"position": 2, "subgroup": self.num_subgroups, "target": 2, "waypoint": 2,
                "neighbours": 5 * self.neighbours,
                "obstacle_points": 3 * self.obstacle_points}[name]
        s = self._start(name)
        return slice(s, s + size)

    def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Named views of observations (..., dim); neighbours (..., K, 5), points (..., K_o, 3)."""
        obs = np.asarray(obs)
        lead = obs.shape[:-1]
        out = {n: obs[..., self.slice(n)] for n in ("position", "subgroup", "target",
                                                    "waypoint")}
        out["neighbours"] = obs[..., self.slice("neighbours")].reshape(*lead, self.neighbours, 5)
        out["obstacle_points"] = obs[..., self.slice("obstacle_points")].reshape(
            *lead, self.obstacle_points, 3)
        return out

    def bounds(self, workspace: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) (dim,) float32 bounds of the observation box."""
        ws = np.asarray(workspace, dtype=float)
        span = float(np.max(ws[1] - ws[0]))
        low = np.full(self.dim, -span)
        high = np.full(self.dim, span)
        low[self.slice("position")], high[self.slice("position")] = ws[0], ws[1]
        low[self.slice("subgroup")], high[self.slice("subgroup")] = 0.0, 1.0
        nb = np.arange(self.neighbours) * 5 + self._start("neighbours")
        for c in (2, 3, 4):
            low[nb + c], high[nb + c] = 0.0, 1.0
        op = np.arange(self.obstacle_points) * 3 + self._start("obstacle_points")
        low[op + 2], high[op + 2] = 0.0, 1.0
        return low.astype(np.float32), high.astype(np.float32)


def build_observations(world, layout: ObservationLayout) -> np.ndarray:
    """Observations (N, dim) float32 of every robot of ``world`` (a :class:`World`), in one
    compiled call with the rest of the state's figures (:meth:`World.observe`,
    :func:`mlccst_env.kernels.observations`): k nearest robots and boundary samples by
    distance (ties by index), the LOS flag from the world's LOS edges."""
    return world.observe(layout.neighbours, layout.obstacle_points)
