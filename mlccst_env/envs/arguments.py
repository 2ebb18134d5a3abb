"""The env's keyword arguments: an unknown one is named with the nearest known one.

Python's own ``TypeError`` ("unexpected keyword argument 'num_robot'") names the key but not
what was meant; every entry point that builds the env (``mlccst_env.parallel_env`` /
``env``, the Gymnasium ids, the TorchRL batched env) checks its keywords here first.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Iterable

from .. import validation as V

__all__ = ["check_env_kwargs"]


@functools.cache
def _env_parameters() -> frozenset[str]:
    from .los_coordination import LOSCoordinationEnv

    params = inspect.signature(LOSCoordinationEnv.__init__).parameters
    return frozenset(params) - {"self"}


def check_env_kwargs(where: str, names: Iterable[str], also: Iterable[str] = ()) -> None:
    """Raise :class:`~mlccst_env.errors.ConfigError` for the first of ``names`` that is not
    a keyword of :class:`~.los_coordination.LOSCoordinationEnv` (nor one of ``also``, the
    caller's own keywords)."""
    known = _env_parameters() | frozenset(also)
    for name in names:
        if name not in known:
            raise V.unknown(where, "keyword argument", name, known)
