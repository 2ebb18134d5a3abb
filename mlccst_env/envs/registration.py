"""Every Gymnasium registration of the package (called on ``import mlccst_env``).

=========================================  ==================================================
id                                         kwargs (entry ``envs.centralized:CentralizedLOSEnv``)
=========================================  ==================================================
``mlccst_env/LOSCoordination-v0``          ``scenario="paper", dynamics="single_integrator"``
``mlccst_env/LOSCoordinationUnicycle-v0``  ``scenario="paper", dynamics="unicycle"``
=========================================  ==================================================

Truncation at ``max_steps`` is done by the env itself, so no ``TimeLimit`` is added.
PettingZoo (1.24-1.28) has no registry; use ``mlccst_env.los_coordination_v0`` there.
"""

from __future__ import annotations

import gymnasium

__all__ = ["GYM_IDS", "register_envs"]

GYM_IDS = {
    "mlccst_env/LOSCoordination-v0": {"scenario": "paper", "dynamics": "single_integrator"},
    "mlccst_env/LOSCoordinationUnicycle-v0": {"scenario": "paper", "dynamics": "unicycle"},
}


def register_envs() -> None:
    """Register the ids above (idempotent)."""
    for env_id, kwargs in GYM_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="mlccst_env.envs.centralized:CentralizedLOSEnv",
            kwargs=dict(kwargs),
            max_episode_steps=None,
        )
