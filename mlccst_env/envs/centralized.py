"""A centralised single-agent Gymnasium view of ``los_coordination_v0`` (joint action)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from ..errors import InputError
from . import actions as A
from .los_coordination import LOSCoordinationEnv

__all__ = ["CentralizedLOSEnv"]


class CentralizedLOSEnv(gymnasium.Env):
    """One controller for the whole team.

    ## Description

    The same task as :class:`~mlccst_env.los_coordination.LOSCoordinationEnv` (see there),
    seen by one agent that commands every robot at once.

    ## Action Space

    ``Box(-u_max, u_max, (2N,), float32)``: ``action.reshape(N, 2)`` are the robots' velocity
    commands, clipped to the box and scaled back to the speed limit ``|u_i| <= u_max`` exactly
    as in the parallel env (:func:`mlccst_env.envs.actions.to_velocity`); NaN/inf raise
    ``InputError``.

    ## Observation Space

    ``Box((N * obs_dim,), float32)``: the per-robot observations of the parallel env,
    concatenated in robot index order (2080 for 40 robots with the defaults).

    ## Rewards

    The mean over robots of the parallel env's per-robot rewards.

    ## Starting State / Episode End

    As the parallel env; ``truncated`` after ``max_steps``, never ``terminated``.

    ## Info

    The team figures: ``connected``, ``lambda2``, ``all_subgroups_connected``,
    ``subgroup_connected`` and ``subgroup_lambda2`` (tuples over subgroups),
    ``min_robot_distance``, ``min_obstacle_distance``, ``task_distance`` (mean distance to the
    task regions), ``step``.

    ## Arguments

    Those of the parallel env.

    ## Version History

    - v0: initial version (ids ``mlccst_env/LOSCoordination-v0`` and
      ``mlccst_env/LOSCoordinationUnicycle-v0``).
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, **kwargs):
        self.par = LOSCoordinationEnv(render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        n = self.par.num_agents_max
        self.num_robots = n
        ob = self.par.observation_space(self.par.possible_agents[0])
        self.observation_space = spaces.Box(np.tile(ob.low, n), np.tile(ob.high, n),
                                            dtype=np.float32)
        u = self.par.limits.u_max
        self.action_space = spaces.Box(-u, u, shape=(2 * n,), dtype=np.float32)

    @property
    def world(self):
        return self.par.world

    @property
    def scenario(self):
        return self.par.scenario

    def _team_obs(self) -> np.ndarray:
        """The parallel env's observations (N, obs_dim), flattened (a copy)."""
        obs = self.par._obs
        if obs is None:
            raise InputError("step() called before reset()")
        return obs.ravel().copy()

    def _team_info(self) -> dict:
        w = self.par._require_world("step()")
        c = w.connectivity()
        return {
            "connected": c.connected,
            "lambda2": c.lambda2,
            "all_subgroups_connected": all(c.subgroup_connected),
            "subgroup_connected": c.subgroup_connected,
            "subgroup_lambda2": c.subgroup_lambda2,
            "min_robot_distance": c.min_robot_distance,
            "min_obstacle_distance": c.min_obstacle_distance,
            "task_distance": float(w.task_distance()),
            "step": int(w.steps),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.par._reset_world(self.np_random)
        return self._team_obs(), self._team_info()

    def step(self, action):
        if self.par.world is None:
            raise InputError("step() called before reset()")
        u = A.to_velocity(A.from_array(action, self.num_robots), self.par.limits.u_max)
        _, rewards, _, truncs, _ = self.par._step_array(u)
        reward = float(np.mean(list(rewards.values())))
        truncated = bool(truncs[self.par.possible_agents[0]])
        return self._team_obs(), reward, False, truncated, self._team_info()

    def render(self):
        return self.par.render()

    def close(self):
        self.par.close()
