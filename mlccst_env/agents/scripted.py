"""Scripted task policies: biased rendezvous and circle formation, plus zero and random.

Every policy has two call shapes:

- team level, from the world state: ``policy.team_action(world) -> (N, 2)``;
- per agent, SB3 style: ``policy.predict(observation, state=None, episode_start=None,
  deterministic=True) -> (action, state)`` with ``observation`` one agent's (obs_dim,) vector,
  a batch (B, obs_dim), or a dict {agent: obs} (then the action is a dict too). The action is
  the env's (``[-1, 1]`` = velocity / u_max with the default ``action_scale="unit"``), while
  ``team_action`` returns m/s.

Nominal controls (all saturated to ``|u_i| <= u_max`` by scaling the vector):

- biased rendezvous (subgroup g, site s): ``u_i = k_c sum_{j in N_i} (x_j - x_i) + pull_i``
  with N_i the LOS neighbours of i in the same subgroup;
- circle formation: ``u_i = pull_i`` toward the robot's slot on the circle (slots fixed at
  reset, see :func:`mlccst_env.scenarios.assign_targets`);
- ``pull_i = k_p (w_i - x_i)`` with ``w_i`` the next waypoint (:mod:`mlccst_env.navigation`):
  the target when in sight, else a roadmap node, which is approached at full speed
  ``u_max (w_i - x_i) / |w_i - x_i|``.

The per-agent form computes the same law from the observation alone; the rendezvous consensus
then sums over the LOS same-subgroup neighbours among the K nearest robots in the observation,
so it equals the team form when K >= subgroup size - 1 (or all LOS neighbours are among the K
nearest). Defaults: ``k_p = 2.0 1/s``, ``k_c = 1.0 1/s``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import validation as V
from ..envs.observation import ObservationLayout
from ..geometry import _kernels
from ..world.limits import saturate
from ..world.tasks import Behavior
from .base import Policy, require_world

if TYPE_CHECKING:  # pragma: no cover
    from ..scenarios import Scenario

__all__ = ["RandomPolicy", "TaskPolicy", "ZeroPolicy", "saturate"]


def _c64(a) -> np.ndarray:
    """``a`` as a writable C-contiguous float64 array (itself when it is one already): the
    compiled law's one signature."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def _rendezvous(scenario: Scenario) -> np.ndarray:
    """Bool (M,): the subgroups that do rendezvous."""
    return np.array([g.behavior is Behavior.RENDEZVOUS for g in scenario.subgroups])


class TaskPolicy(Policy):
    """Biased rendezvous / circle formation per subgroup (module docstring).

    :param scenario: gives each subgroup's behaviour and ``u_max``.
    :param layout: observation layout for :meth:`predict` (default: K = 6, K_o = 4).
    :param k_p: pull gain (1/s). :param k_c: consensus gain (1/s).
    """

    def __init__(self, scenario: Scenario, layout: ObservationLayout | None = None,
                 k_p: float = 2.0, k_c: float = 1.0, *, action_scale: str = "unit"):
        super().__init__(scenario, layout, action_scale=action_scale)
        self.k_p, self.k_c = float(k_p), float(k_c)
        self._rendezvous = _rendezvous(scenario)
        self._rz_scenario = scenario
        self._groups: np.ndarray | None = None

    def _pull(self, to_wp: np.ndarray, to_target: np.ndarray) -> np.ndarray:
        at_target = np.linalg.norm(to_wp - to_target, axis=1) < 1e-9
        d = np.linalg.norm(to_wp, axis=1, keepdims=True)
        full = self.u_max * to_wp / np.maximum(d, 1e-12)
        return np.where(at_target[:, None], self.k_p * to_wp, full)

    def team_action(self, world) -> np.ndarray:
        """Nominal controls (N, 2) for the whole team from the world state."""
        require_world(world, f"{type(self).__name__}.team_action")
        return self.command(world, *self.plan(world))

    def plan(self, world) -> tuple[np.ndarray, np.ndarray]:
        """``(targets (N, 2), waypoints (N, 2))`` the law pulls toward this step: the world's
        own (the slots assigned at reset and the roadmap's next waypoints toward them)."""
        return world.targets, world.waypoints()

    def command(self, world, targets: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
        """The law of the module docstring toward ``targets`` (N, 2) through ``waypoints``
        (N, 2) (:meth:`team_action` passes the world's own): what a policy that moves the
        targets (:class:`~.escape.EscapePolicy`) commands."""
        if world.scenario is not self._rz_scenario:  # a new map (scenario="random")
            self._rendezvous, self._rz_scenario = _rendezvous(world.scenario), world.scenario
            self._groups = None
        if self._groups is None or len(self._groups) != world.num_robots:
            self._groups = np.array(world.groups, dtype=np.int64)  # writable: one signature
        return _kernels().task_command(
            _c64(world.positions), _c64(targets), _c64(waypoints), self._groups,
            self._rendezvous, np.ascontiguousarray(world.los_edges(), dtype=np.int64),
            self.k_p, self.k_c, self.u_max)

    def _act_obs(self, obs: np.ndarray) -> np.ndarray:
        v = self.layout.split(obs)
        u = self._pull(v["waypoint"], v["target"])
        group = np.argmax(v["subgroup"], axis=1)
        nb = v["neighbours"]
        use = (nb[..., 2] > 0) & (nb[..., 3] > 0) & (nb[..., 4] > 0)
        cons = np.sum(nb[..., :2] * use[..., None], axis=1)
        u = u + self.k_c * cons * self._rendezvous[group][:, None]
        return saturate(u, self.u_max)


class ZeroPolicy(Policy):
    """Zero velocity for every robot."""

    def team_action(self, world) -> np.ndarray:
        return np.zeros((require_world(world, "ZeroPolicy.team_action").num_robots, 2))

    def _act_obs(self, obs):
        return np.zeros((len(obs), 2))


class RandomPolicy(Policy):
    """Uniform random velocities in the box ``[-u_max, u_max]^2`` (actions: the whole action
    box), seeded.

    :param seed: seed of the policy's own ``numpy.random.Generator``.
    """

    def __init__(self, scenario: Scenario, layout: ObservationLayout | None = None,
                 seed: int | None = None, *, action_scale: str = "unit"):
        super().__init__(scenario, layout, action_scale=action_scale)
        self.rng = np.random.default_rng(V.seed("RandomPolicy", seed))

    def team_action(self, world) -> np.ndarray:
        require_world(world, "RandomPolicy.team_action")
        return self.rng.uniform(-self.u_max, self.u_max, size=(world.num_robots, 2))

    def _act_obs(self, obs):
        return self.rng.uniform(-self.u_max, self.u_max, size=(len(obs), 2))
