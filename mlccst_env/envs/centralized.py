"""A centralised single-agent Gymnasium view of ``los_coordination_v2`` (joint action), with
or without the MLCCST shield in it."""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np
from gymnasium import spaces

from .. import validation as V
from ..errors import ConfigError, InputError
from . import actions as A
from .arguments import check_env_kwargs
from .los_coordination import LOSCoordinationEnv

if TYPE_CHECKING:  # pragma: no cover
    from ..wrappers import MLCCSTShield

__all__ = ["CentralizedLOSEnv", "make_v0", "make_v1"]


class CentralizedLOSEnv(gymnasium.Env):
    """One controller for the whole team.

    ## Description

    The same task as :class:`~mlccst_env.envs.LOSCoordinationEnv` (see there), seen by one
    agent that commands every robot at once. With ``shield="mlccst"`` (or ``"fixed"``,
    ``"mccst"``, ``"none"``: the method names of :class:`~mlccst_env.wrappers.MLCCSTShield`)
    every joint action goes through the filter first, exactly as in the shielded parallel env.

    ## Action Space

    ``Box(-1, 1, (2N,), float32)``: ``action.reshape(N, 2)`` are the robots' commands as
    fractions of ``u_max``, clipped to the box and scaled back to the speed limit
    ``|u_i| <= u_max`` exactly as in the parallel env (:func:`mlccst_env.envs.actions.to_velocity`;
    ``action_scale="velocity"``: ``Box(-u_max, u_max)`` in m/s); NaN/inf raise ``InputError``.
    With the parallel env's ``escape_trigger`` each robot has three entries (``(3N,)``,
    ``action.reshape(N, 3)``), and sub-goal actions are sub-goals here too.

    ## Observation Space

    ``Box((N * obs_dim,), float32)``: the per-robot observations of the parallel env,
    concatenated in robot index order (2080 for 40 robots with the defaults).

    ## Rewards

    The mean over robots of the parallel env's per-robot rewards (with a shield: of the
    shielded env's, including its ``correction_penalty`` term).

    ## Starting State / Episode End

    As the parallel env; ``truncated`` after ``max_cycles``, never ``terminated``; a step
    after that raises ``InputError`` (call ``reset()``).

    ## Info

    The team figures: ``connected``, ``lambda2``, ``all_subgroups_connected``,
    ``subgroup_connected`` and ``subgroup_lambda2`` (tuples over subgroups),
    ``min_robot_distance``, ``min_obstacle_distance``, ``task_distance`` (mean distance to the
    task regions), ``step``, ``cost`` (the sum of the robots' safe-RL costs of the parallel
    env: collisions, disconnections and, with a shield, corrected commands). With a shield
    also the team's flat ``shield_*`` figures
    (:data:`~mlccst_env.shield.report.TEAM_INFO_KEYS`: status code, intervened, fallback,
    unsafe, mean deviation, spans_team / spans_subgroups, backtracks, edge counts), neutral at
    reset; the full report is ``env.unwrapped.shield.last_report``.

    ## Arguments

    Those of the parallel env, plus ``shield=None`` (a method name), ``shield_params=None``
    (the filter's knobs, :class:`~mlccst_env.shield.ShieldParams` fields) and
    ``correction_penalty=0.0`` (as for ``MLCCSTShield``).

    ## Version History

    - v2: the parallel env's v2 task (reward toward the task region, holdable circle slots;
      ids ``mlccst_env/LOSCoordination-v2``, ``...Unicycle-v2``).
    - v1: actions in ``[-1, 1]`` scaled by ``u_max``; the v1 unicycle map; ``max_cycles``;
      ``shield=`` (ids ``mlccst_env/LOSCoordination-v1``, ``...Unicycle-v1``, still
      registered; they warn).
    - v0: initial version, m/s actions (ids ``mlccst_env/LOSCoordination-v0`` and
      ``mlccst_env/LOSCoordinationUnicycle-v0``, still registered; they warn).
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, shield: str | None = None,
                 shield_params: dict | None = None, correction_penalty: float = 0.0, **kwargs):
        check_env_kwargs("the Gymnasium env", kwargs,
                         also=("shield", "shield_params", "correction_penalty"))
        self.par = LOSCoordinationEnv(render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        n = self.par.num_agents_max
        self.num_robots = n
        self.shield: MLCCSTShield | None = None
        if shield is not None:
            from ..wrappers import MLCCSTShield

            if shield_params is not None and not isinstance(shield_params, dict):
                raise ConfigError(f"shield_params must be a dict of filter knobs, got "
                                  f"{shield_params!r}")
            self.shield = MLCCSTShield(self.par, method=shield,
                                       correction_penalty=correction_penalty,
                                       **(shield_params or {}))
        elif shield_params or correction_penalty:
            raise ConfigError("shield_params and correction_penalty need shield=METHOD "
                              "(e.g. shield='mlccst')")
        ob = self.par.observation_space(self.par.possible_agents[0])
        self.observation_space = spaces.Box(np.tile(ob.low, n), np.tile(ob.high, n),
                                            dtype=np.float32)
        bound = A.action_bound(self.par.limits.u_max, self.par.action_scale)
        self.action_space = spaces.Box(-bound, bound, shape=(self.par.action_dim * n,),
                                       dtype=np.float32)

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
        info: dict[str, Any] = {
            "connected": c.connected,
            "lambda2": c.lambda2,
            "all_subgroups_connected": all(c.subgroup_connected),
            "subgroup_connected": c.subgroup_connected,
            "subgroup_lambda2": c.subgroup_lambda2,
            "min_robot_distance": c.min_robot_distance,
            "min_obstacle_distance": c.min_obstacle_distance,
            "task_distance": float(w.task_distance()),
            "step": int(w.steps),
            "cost": float(self.par._costs(w, c).sum()),
        }
        if self.shield is not None:
            from ..shield.report import neutral_info

            rep = self.shield.last_report
            info.update(neutral_info(team=True) if rep is None else rep.info())
            if rep is not None:
                info["cost"] += float(rep.corrected.sum())
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        seed = V.seed("reset()", seed)
        super().reset(seed=seed)
        if self.shield is not None:
            self.shield.reset_filter()
        self.par._reset_world(self.np_random, map_seed=seed)  # a new map for "random"
        if self.shield is not None:
            self.shield.sync_scenario()
        return self._team_obs(), self._team_info()

    def step(self, action):
        self.par.check_can_step()  # before reset() / after truncation: InputError
        a = A.from_array(action, self.num_robots, self.par.action_dim)
        if self.shield is None:
            u = self.par.action_array_to_velocity(a)  # sub-goals and holds included
            _, rewards, _, truncs, _ = self.par._step_array(u)
        else:
            agents = self.par.possible_agents
            _, rewards, _, truncs, _ = self.shield.step({g: a[i] for i, g in enumerate(agents)})
        reward = float(np.mean(list(rewards.values())))
        truncated = bool(truncs[self.par.possible_agents[0]])
        return self._team_obs(), reward, False, truncated, self._team_info()

    def render(self):
        return self.par.render()

    def close(self):
        self.par.close()


def make_v1(**kwargs) -> CentralizedLOSEnv:
    """Entry point of the deprecated ``...-v1`` ids: v1's task (``slots="even"``,
    ``reward="slot"``)."""
    from ..los_coordination_v1 import V1_TASK

    warnings.warn("the mlccst_env/...-v1 Gymnasium ids are deprecated: use -v2, whose reward is "
                  "progress toward the task region and whose circle slots the team can hold "
                  "LOS connected", DeprecationWarning, stacklevel=2)
    for key, value in V1_TASK.items():
        kwargs.setdefault(key, value)
    return CentralizedLOSEnv(**kwargs)


def make_v0(**kwargs) -> CentralizedLOSEnv:
    """Entry point of the deprecated ``...-v0`` ids: m/s actions (``action_scale="velocity"``)
    and v1's task."""
    from ..los_coordination_v1 import V1_TASK

    warnings.warn("the mlccst_env/...-v0 Gymnasium ids are deprecated: use -v2, whose actions "
                  "are in [-1, 1] and scaled by u_max (v0 keeps m/s actions)",
                  DeprecationWarning, stacklevel=2)
    kwargs.setdefault("action_scale", "velocity")
    for key, value in V1_TASK.items():
        kwargs.setdefault(key, value)
    return CentralizedLOSEnv(**kwargs)
