"""``los_coordination_v0`` (deprecated): the env with v0's m/s actions.

``parallel_env(**kwargs)`` / ``env(**kwargs)`` warn (``DeprecationWarning``) and build
:class:`~mlccst_env.envs.LOSCoordinationEnv` with ``action_scale="velocity"``: per agent
``Box(-u_max, u_max, (2,))``, the action is the velocity in m/s, and v1's task
(``slots="even"``, ``reward="slot"``). Everything else is v2's, including the unicycle map
``v = u . h`` (the 0.1 map is not kept) and ``max_cycles``.
``metadata["name"]`` of the instances is ``"los_coordination_v0"``. Use
:mod:`mlccst_env.los_coordination_v2` (``mlccst_env.parallel_env``) for new code.
"""

from __future__ import annotations

import warnings

from pettingzoo.utils.conversions import parallel_to_aec

from .envs.los_coordination import LOSCoordinationEnv
from .los_coordination_v1 import V1_TASK

__all__ = ["env", "parallel_env", "raw_env"]

raw_env = LOSCoordinationEnv

_MESSAGE = ("los_coordination_v0 is deprecated: use los_coordination_v2 (mlccst_env.parallel_env),"
            " whose actions are in [-1, 1] and scaled by u_max; v0 keeps m/s actions "
            "(action_scale='velocity')")


def _v0(kwargs: dict) -> LOSCoordinationEnv:
    warnings.warn(_MESSAGE, DeprecationWarning, stacklevel=3)
    kwargs.setdefault("action_scale", "velocity")
    for key, value in V1_TASK.items():
        kwargs.setdefault(key, value)
    par = LOSCoordinationEnv(**kwargs)
    par.metadata = dict(par.metadata, name="los_coordination_v0")
    return par


def parallel_env(**kwargs) -> LOSCoordinationEnv:
    """The parallel environment with m/s actions (deprecated)."""
    return _v0(kwargs)


def env(**kwargs):
    """The AEC environment with m/s actions (deprecated)."""
    return parallel_to_aec(_v0(kwargs))
