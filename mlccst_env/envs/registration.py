"""Every Gymnasium registration of the package (made when Gymnasium is imported, see
``mlccst_env/_gym_hook.py``).

=========================================  ==================================================
id                                         kwargs
=========================================  ==================================================
``mlccst_env/LOSCoordination-v2``          ``scenario="paper", dynamics="single_integrator"``
``mlccst_env/LOSCoordinationUnicycle-v2``  ``scenario="paper", dynamics="unicycle"``
``mlccst_env/LOSCoordination-v1``          deprecated (warns): v2 with v1's task
``mlccst_env/LOSCoordinationUnicycle-v1``  deprecated (warns): the same, unicycle
``mlccst_env/LOSCoordination-v0``          deprecated (warns): v1 with m/s actions
``mlccst_env/LOSCoordinationUnicycle-v0``  deprecated (warns): v1 unicycle with m/s actions
=========================================  ==================================================

Entry point ``envs.centralized:CentralizedLOSEnv`` (v1: ``envs.centralized:make_v1``, which
sets v1's task; v0: ``envs.centralized:make_v0``, which also sets ``action_scale="velocity"``).
Any keyword of the env passes through ``gymnasium.make``, including ``shield="mlccst"``
(``"fixed"``, ``"mccst"``, ``"none"``), ``shield_params={...}``
and ``max_cycles``. Truncation at ``max_cycles`` is done by the env itself, so no ``TimeLimit``
is added. PettingZoo (1.24-1.28) has no registry; use ``mlccst_env.los_coordination_v2`` there.

In a process that has not imported ``mlccst_env`` (a Ray or multiprocessing worker that builds
its env from the id alone), write the id with its module,
``"mlccst_env:mlccst_env/LOSCoordination-v2"``: Gymnasium imports the module before the
lookup, which registers the ids.
"""

from __future__ import annotations

import gymnasium

__all__ = ["GYM_IDS", "register_envs"]

_V2 = "mlccst_env.envs.centralized:CentralizedLOSEnv"
_V1 = "mlccst_env.envs.centralized:make_v1"
_V0 = "mlccst_env.envs.centralized:make_v0"

#: id -> (entry point, kwargs)
GYM_IDS = {
    "mlccst_env/LOSCoordination-v2": (_V2, {"scenario": "paper",
                                            "dynamics": "single_integrator"}),
    "mlccst_env/LOSCoordinationUnicycle-v2": (_V2, {"scenario": "paper", "dynamics": "unicycle"}),
    "mlccst_env/LOSCoordination-v1": (_V1, {"scenario": "paper",
                                            "dynamics": "single_integrator"}),
    "mlccst_env/LOSCoordinationUnicycle-v1": (_V1, {"scenario": "paper", "dynamics": "unicycle"}),
    "mlccst_env/LOSCoordination-v0": (_V0, {"scenario": "paper",
                                            "dynamics": "single_integrator"}),
    "mlccst_env/LOSCoordinationUnicycle-v0": (_V0, {"scenario": "paper", "dynamics": "unicycle"}),
}


def register_envs() -> None:
    """Register the ids above (idempotent)."""
    for env_id, (entry_point, kwargs) in GYM_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(id=env_id, entry_point=entry_point, kwargs=dict(kwargs),
                           max_episode_steps=None)
