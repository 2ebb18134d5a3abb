"""mlccst_env: multi-robot LOS connectivity environment and the MLCCST safety filter.

Importing the package is light (numpy and scipy only); the environment names below load
PettingZoo and Gymnasium on first use, and the Gymnasium ids are registered as soon as
Gymnasium is imported (``gymnasium.make("mlccst_env/LOSCoordination-v2")``).

Package map: ``scenarios`` (what a task is) -> ``world`` (limits, dynamics, state) ->
``envs`` (PettingZoo / Gymnasium plumbing) ; ``shield`` (the filter: candidates -> tree -> rows
-> qp -> verify -> report) -> ``wrappers`` (the shield on an env) ; ``agents``,
``experiments``, ``training``, ``cli`` on top.
"""

from __future__ import annotations

import importlib
from typing import Any

from . import _gym_hook
from ._version import __version__

__all__ = [
    "MLCCSTFilter",
    "MLCCSTShield",
    "ShieldParams",
    "ShieldReport",
    "WorldLimits",
    "__version__",
    "env",
    "los_coordination_v0",
    "los_coordination_v1",
    "los_coordination_v2",
    "parallel_env",
]

_LAZY = {
    "env": ("los_coordination_v2", "env"),
    "parallel_env": ("los_coordination_v2", "parallel_env"),
    "los_coordination_v0": ("los_coordination_v0", None),
    "los_coordination_v1": ("los_coordination_v1", None),
    "los_coordination_v2": ("los_coordination_v2", None),
    "MLCCSTShield": ("wrappers", "MLCCSTShield"),
    "MLCCSTFilter": ("shield", "MLCCSTFilter"),
    "ShieldParams": ("shield", "ShieldParams"),
    "ShieldReport": ("shield", "ShieldReport"),
    "WorldLimits": ("world", "WorldLimits"),
}

_gym_hook.install()


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module, attr = _LAZY[name]
        mod = importlib.import_module(f".{module}", __name__)
        value = mod if attr is None else getattr(mod, attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
