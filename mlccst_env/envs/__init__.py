"""The environments: PettingZoo parallel env, its observation and rendering, the Gymnasium view.

- :mod:`.los_coordination` - :class:`LOSCoordinationEnv` (``los_coordination_v1``);
- :mod:`.actions` - actions <-> joint velocity command, the action scales (one definition);
- :mod:`.observation` - per-robot observation layout, built for the team at once;
- :mod:`.rendering` - matplotlib frames (extra ``viz``);
- :mod:`.centralized` - :class:`CentralizedLOSEnv`, the single-agent Gymnasium view;
- :mod:`.registration` - the Gymnasium ids.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["CentralizedLOSEnv", "LOSCoordinationEnv", "ObservationLayout", "build_observations"]

# loaded on first use, so that `envs.observation` (used by the scripted policies) does not
# pull in PettingZoo and Gymnasium
_LAZY = {"CentralizedLOSEnv": "centralized", "LOSCoordinationEnv": "los_coordination",
         "ObservationLayout": "observation", "build_observations": "observation"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
