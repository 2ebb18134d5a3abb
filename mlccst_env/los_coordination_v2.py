"""``los_coordination_v2``: versioned entry points of :class:`LOSCoordinationEnv` (the current
version; ``mlccst_env.parallel_env`` / ``mlccst_env.env`` are these).

- ``parallel_env(**kwargs)``: the PettingZoo ParallelEnv;
- ``env(**kwargs)``: the AEC version (``parallel_to_aec``, which adds PettingZoo's
  ``OrderEnforcingWrapper``). No ``AssertOutOfBoundsWrapper``: the env clips out-of-box
  actions itself (documented behaviour) and raises package errors on bad ones;
- ``raw_env``: the env class.

Keyword arguments are those of :class:`~mlccst_env.envs.LOSCoordinationEnv`; every one has a
default, and the episode length is ``max_cycles`` (so ``pettingzoo.test.max_cycles_test``
takes this module as it is). What changed from v1 is in the class docstring's Version History.
"""

from __future__ import annotations

from pettingzoo.utils.conversions import parallel_to_aec

from .envs.arguments import check_env_kwargs
from .envs.los_coordination import LOSCoordinationEnv

__all__ = ["env", "parallel_env", "raw_env"]

raw_env = LOSCoordinationEnv


def parallel_env(**kwargs) -> LOSCoordinationEnv:
    """The parallel environment."""
    check_env_kwargs("parallel_env", kwargs)
    return LOSCoordinationEnv(**kwargs)


def env(**kwargs):
    """The AEC environment (PettingZoo's converter with its order-enforcing wrapper)."""
    check_env_kwargs("env", kwargs)
    return parallel_to_aec(LOSCoordinationEnv(**kwargs))
