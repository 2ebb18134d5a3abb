"""The call shapes every policy of the package has (:class:`Policy`)."""

from __future__ import annotations

import numpy as np

from ..envs.actions import check_action_scale, velocity_to_action
from ..envs.observation import ObservationLayout
from ..errors import InputError
from ..scenarios.spec import Scenario
from ..world import World

__all__ = ["Policy"]


class Policy:
    """Base of the package's policies: the scenario's speed limit and observation layout, and
    the SB3 ``predict`` call shape over :meth:`_act_obs`; subclasses also give
    ``team_action(world) -> (N, 2)``.

    Units: ``team_action`` returns physical velocities (m/s); ``predict`` returns env actions,
    what ``env.step`` takes: ``velocity / u_max`` in ``[-1, 1]`` for ``action_scale="unit"``
    (``los_coordination_v1``/``v2``, the default), m/s for ``"velocity"`` (v0)
    (:func:`mlccst_env.envs.actions.velocity_to_action`).
    """

    def __init__(self, scenario: Scenario, layout: ObservationLayout | None = None, *,
                 action_scale: str = "unit"):
        if not isinstance(scenario, Scenario):
            raise InputError(f"{type(self).__name__} takes a Scenario (env.unwrapped.scenario, "
                             f"or load_scenario(name)), got {type(scenario).__name__}")
        self.scenario = scenario
        self.u_max = scenario.limits.u_max
        self.layout = layout or ObservationLayout(scenario.num_subgroups)
        self.action_scale = check_action_scale(action_scale)

    def _act_obs(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """SB3-style call: env action (float32) for one observation, a batch, or a dict of
        them (class docstring for the units)."""
        if isinstance(observation, dict):
            keys = list(observation)
            batch = np.stack([np.asarray(observation[a], dtype=float) for a in keys])
            act = self.predict(batch, state, episode_start, deterministic)[0]
            return {a: act[i] for i, a in enumerate(keys)}, state
        obs = np.asarray(observation, dtype=float)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if batch.ndim != 2 or batch.shape[1] != self.layout.dim:
            raise InputError(
                f"observation must have shape ({self.layout.dim},) or (B, {self.layout.dim}), "
                f"got {obs.shape}"
            )
        act = velocity_to_action(self._act_obs(batch), self.u_max,
                                 self.action_scale).astype(np.float32)
        return (act[0] if single else act), state


def require_world(world, who: str):
    """``world`` if it is a :class:`~mlccst_env.world.World`, else an :class:`InputError`
    saying where one comes from."""
    if not isinstance(world, World):
        raise InputError(f"{who} needs a World (env.unwrapped.world, after reset()), got "
                         f"{type(world).__name__}")
    return world
