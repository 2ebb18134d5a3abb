"""A native batched TorchRL env: B copies of ``los_coordination_v2``, tensors in and out.

:class:`LOSCoordinationEnv` is a TorchRL ``EnvBase`` with ``batch_size=[B]`` (VMAS's shape):
one ``step`` takes the actions of all B copies as one tensor and returns one TensorDict, with
no per-agent dicts on the way (the PettingZoo route through ``PettingZooWrapper`` spends most
of its time turning dicts into tensors, ``docs/ecosystem.md``). Where it can (below), a step
is two compiled calls for all B copies: the filter's (``kernels.filter_batch``) and the
advance's (``kernels.env_batch``); other copies go through the env's and the shield's array
paths (:meth:`mlccst_env.envs.LOSCoordinationEnv.advance`,
:meth:`mlccst_env.wrappers.MLCCSTShield.step_array`), one after the other in this process.

Keys (group ``"robot"`` by default, the PettingZooWrapper's layout; ``group_map="subgroup"``
gives one group ``subgroup_<k>`` per subgroup, in robot order):

==================================  ============  ========================================
key                                 shape         content
==================================  ============  ========================================
``(group, "observation")``          (B, n, dim)   the robots' observations (float32)
``(group, "action")``               (B, n, 2)     actions in [-1, 1] (times u_max m/s; 3 entries
                                                  with the env's ``escape_trigger``)
``("next", group, "reward")``       (B, n, 1)     the env's rewards (with the shield's
                                                  penalties)
``(group, "done"|"terminated"|      (B, n, 1)     per robot; ``done``, ``terminated``,
"truncated")``, and at the root     (B, 1)        ``truncated`` at the root for the copy
``(group, "info", key)``            (B, n)        float32: the env's per-robot infos
                                                  (``connected``, ``task_distance``,
                                                  ``cost``, ...) and the shield's flat
                                                  ``shield_*`` figures, as PettingZooWrapper
                                                  stores them, and (shielded) the
                                                  robot's ``applied_speed`` (m/s, 0 after a
                                                  reset)
``"state"``                         (B, 6N)       with ``return_state=True``: the env's
                                                  ``state()`` (for centralised critics)
==================================  ============  ========================================

``info_level="basic"`` skips the algebraic connectivity (``lambda2``, ``subgroup_lambda2``
are NaN), which nothing the policy sees or is paid depends on. With either body (single
integrator or unicycle) and the observation blocks of
:class:`~mlccst_env.envs.batch.BatchAdvance`, every copy's step (filter, dynamics,
observations, rewards, infos) is compiled: one call for copies on one map, one call per copy
on maps of their own (``scenario="random"``, a new map per episode); the rest (resets, the
escape controller's blocks) runs per copy, with the same results bit for bit.

The compiled step keeps the copies' state in arrays: ``env.copies`` (the B PettingZoo envs,
shielded: their wrappers) hands them out up to date, and the next step reloads every copy's
state from them, so a change made there (a robot moved, a filter reset) is what it steps
(taking ``env.copies`` every step costs a reload of every copy per step).

Copies whose episode ended are reset by TorchRL's auto-reset (``"_reset"``); copy b is seeded
with ``seed + b`` by :meth:`set_seed` (and continues its own generator otherwise), so a run is
reproducible whatever B is.
"""

from __future__ import annotations

from ..errors import require

__all__ = ["LOSCoordinationEnv"]


def __getattr__(name: str):
    if name == "LOSCoordinationEnv":
        require("torchrl", "torchrl")
        from .batched import LOSCoordinationEnv

        return LOSCoordinationEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
