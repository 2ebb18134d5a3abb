"""``los_coordination_v1`` (deprecated): the env with v1's task.

``parallel_env(**kwargs)`` / ``env(**kwargs)`` warn (``DeprecationWarning``) and build
:class:`~mlccst_env.envs.LOSCoordinationEnv` with ``slots="even"`` (circle slots spread evenly,
which the team cannot always hold LOS connected) and ``reward="slot"`` (progress toward the
own slot, not toward the task region the metrics measure). Everything else is v2's.
``metadata["name"]`` of the instances is ``"los_coordination_v1"``. Use
:mod:`mlccst_env.los_coordination_v2` (``mlccst_env.parallel_env``) for new code; a model
trained on v1 loads with :func:`mlccst_env.training.load_trained`, which builds its env.
"""

from __future__ import annotations

import warnings

from pettingzoo.utils.conversions import parallel_to_aec

from .envs.los_coordination import LOSCoordinationEnv

__all__ = ["V1_TASK", "env", "parallel_env", "raw_env"]

raw_env = LOSCoordinationEnv

#: the keyword arguments that make the v2 env v1's
V1_TASK = {"slots": "even", "reward": "slot"}

_MESSAGE = ("los_coordination_v1 is deprecated: use los_coordination_v2 (mlccst_env.parallel_env),"
            " whose reward is progress toward the task region and whose circle slots the team "
            "can hold LOS connected; v1 keeps even slots and the slot reward")


def make(warn: bool = True, **kwargs) -> LOSCoordinationEnv:
    """The v1 env (``warn=False``: without the deprecation warning, for loading v1 runs)."""
    if warn:
        warnings.warn(_MESSAGE, DeprecationWarning, stacklevel=3)
    for key, value in V1_TASK.items():
        kwargs.setdefault(key, value)
    par = LOSCoordinationEnv(**kwargs)
    par.metadata = dict(par.metadata, name="los_coordination_v1")
    return par


def parallel_env(**kwargs) -> LOSCoordinationEnv:
    """The parallel environment with v1's task (deprecated)."""
    return make(**kwargs)


def env(**kwargs):
    """The AEC environment with v1's task (deprecated)."""
    return parallel_to_aec(make(**kwargs))
