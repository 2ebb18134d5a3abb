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
from pettingzoo.utils.wrappers import BaseWrapper

from .envs.arguments import check_env_kwargs
from .envs.los_coordination import LOSCoordinationEnv
from .errors import InputError

__all__ = ["env", "parallel_env", "raw_env"]

raw_env = LOSCoordinationEnv


def parallel_env(**kwargs) -> LOSCoordinationEnv:
    """The parallel environment."""
    check_env_kwargs("parallel_env", kwargs)
    return LOSCoordinationEnv(**kwargs)


class _DoneAgentsStepNone(BaseWrapper):
    """PettingZoo's converter asserts (an empty ``AssertionError``, its state already
    changed) when a done agent is stepped with an action; this names the agent first."""

    def step(self, action) -> None:
        agent = self.agent_selection
        if action is not None and (self.terminations.get(agent) or self.truncations.get(agent)):
            raise InputError(f"{agent} is done (its episode ended): step(None) for it until "
                             f"the cycle ends, or reset()")
        self.env.step(action)

    def __str__(self) -> str:
        return str(self.env)  # the converter's own name: this wrapper only checks


def env(**kwargs):
    """The AEC environment (PettingZoo's converter with its order-enforcing wrapper; a done
    agent stepped with an action is an :class:`~mlccst_env.errors.InputError`)."""
    check_env_kwargs("env", kwargs)
    return _DoneAgentsStepNone(parallel_to_aec(LOSCoordinationEnv(**kwargs)))
