"""From agents' actions to the joint velocity command (N, 2): the one definition both env
views (PettingZoo parallel, centralised Gymnasium) use.

An action is a planar velocity command (m/s). It is clipped componentwise to the action box
``[-u_max, u_max]^2`` and then scaled back radially to the speed limit ``|u_i| <= u_max``
(the box's corners would allow sqrt(2) u_max): :func:`to_velocity`. Wrong shapes, NaN/inf and
unknown agents raise package errors before anything moves.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import InputError, UnknownAgentError
from ..world.limits import saturate

__all__ = ["agent_index", "from_array", "from_dict", "to_velocity"]


def to_velocity(u: np.ndarray, u_max: float) -> np.ndarray:
    """Joint command (N, 2): ``u`` clipped to the action box, then saturated to ``u_max``."""
    return saturate(np.clip(u, -u_max, u_max), u_max)


def agent_index(index: Mapping[str, int], agent) -> int:
    """Robot index of ``agent`` or :class:`UnknownAgentError` naming it."""
    try:
        return index[agent]
    except (KeyError, TypeError):
        raise UnknownAgentError(
            f"unknown agent {agent!r}; agents are robot_0 .. robot_{len(index) - 1}"
        ) from None


def from_dict(actions, index: Mapping[str, int]) -> np.ndarray:
    """Validated raw joint action (N, 2) float64 from ``{agent: (2,) array}``.

    ``None`` or a missing agent means zero velocity.
    """
    if not isinstance(actions, Mapping):
        raise InputError(f"actions must be a dict {{agent: (2,) array}}, got "
                         f"{type(actions).__name__}")
    u = np.zeros((len(index), 2))
    for agent, a in actions.items():
        i = agent_index(index, agent)
        if a is None:
            continue
        try:
            a = np.asarray(a, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"action of {agent} must be numeric, got {a!r}") from None
        if a.shape != (2,):
            raise InputError(f"action of {agent} must have shape (2,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"action of {agent} has a non-finite entry: {a.tolist()}")
        u[i] = a
    return u


def from_array(action, n: int) -> np.ndarray:
    """Validated raw joint action (N, 2) float64 from a (2N,) or (N, 2) array."""
    try:
        a = np.asarray(action, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"action must be numeric, got {action!r}") from None
    if a.shape not in ((2 * n,), (n, 2)):
        raise InputError(f"action must have shape ({2 * n},) or ({n}, 2), got {a.shape}")
    a = a.reshape(n, 2)
    if not np.all(np.isfinite(a)):
        robot = int(np.argwhere(~np.isfinite(a))[0, 0])
        raise InputError(f"action has a non-finite entry at robot {robot}")
    return a
