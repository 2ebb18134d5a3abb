"""From agents' actions to the joint velocity command (N, 2), and back: the one definition both
env views (PettingZoo parallel, centralised Gymnasium), the shield wrapper and the policies use.

Two action scales (:data:`ACTION_SCALES`, the env's ``action_scale=``):

=============  =================  ==========================================================
scale          action box         velocity commanded (m/s)
=============  =================  ==========================================================
``"unit"``     ``[-1, 1]^2``      ``u_max * a`` (``los_coordination_v1``, the default; the
                                  RL libraries' convention: SB3's ``check_env`` is silent,
                                  unit-variance exploration noise does not saturate)
``"velocity"`` ``[-u_max, u_max]^2``  ``a`` itself (``los_coordination_v0``)
=============  =================  ==========================================================

Either way the action is clipped componentwise to its box and the velocity is then scaled back
radially to the speed limit ``|u_i| <= u_max`` (the box's corners would allow sqrt(2) u_max):
:func:`to_velocity`. :func:`velocity_to_action` is its inverse on the speed disk (a physical
command in m/s, e.g. ``TaskPolicy.team_action(world)``, -> what ``env.step`` takes).
Wrong shapes, NaN/inf and unknown agents raise package errors before anything moves.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import ConfigError, InputError, UnknownAgentError
from ..geometry import _kernels
from ..world.limits import saturate

__all__ = ["ACTION_SCALES", "action_bound", "action_entries", "agent_index",
           "check_action_scale", "from_array", "from_dict", "hold_share", "subgoal_offsets",
           "through_nominal", "to_velocity", "velocity_map", "velocity_to_action",
           "with_no_vote"]

ACTION_SCALES = ("unit", "velocity")


def check_action_scale(scale) -> str:
    """``scale`` if it is one of :data:`ACTION_SCALES`, else :class:`ConfigError`."""
    if not (isinstance(scale, str) and scale in ACTION_SCALES):
        raise ConfigError(f"action_scale must be one of {', '.join(map(repr, ACTION_SCALES))}, "
                          f"got {scale!r}")
    return scale


def action_bound(u_max: float, scale: str = "unit") -> float:
    """Half-width of the action box: 1 (``"unit"``) or ``u_max`` (``"velocity"``)."""
    return 1.0 if check_action_scale(scale) == "unit" else float(u_max)


def velocity_map(u_max: float, scale: str = "unit") -> tuple[float, float, float]:
    """(bound, factor, u_max): the arguments of :func:`mlccst_env.kernels.clip_saturate`
    that :func:`to_velocity` applies (clip to +-bound, times factor, saturate to u_max)."""
    u_max = float(u_max)
    return (1.0, u_max, u_max) if check_action_scale(scale) == "unit" else (u_max, 1.0, u_max)


def to_velocity(action: np.ndarray, u_max: float, scale: str = "unit") -> np.ndarray:
    """Velocity (..., 2) in m/s of validated actions: clipped to the action box, multiplied
    by ``u_max`` for the unit scale, then saturated to ``|u_i| <= u_max`` (one compiled
    pass, :func:`mlccst_env.kernels.clip_saturate`)."""
    a = np.asarray(action, dtype=np.float64)
    flat = np.ascontiguousarray(a.reshape(-1, 2))
    return _kernels().clip_saturate(flat, *velocity_map(u_max, scale)).reshape(a.shape)


def velocity_to_action(u: np.ndarray, u_max: float, scale: str = "unit") -> np.ndarray:
    """The action (..., 2) float64 that commands velocity ``u`` (m/s, saturated to ``u_max``
    first): ``u / u_max`` for the unit scale, ``u`` for ``"velocity"``.

    ``to_velocity(velocity_to_action(u))`` is ``u`` up to one rounding (relative 1e-16) for
    every ``|u| <= u_max``; float64, so the shield hands its certified command to the env
    without a float32 rounding.
    """
    u = saturate(np.asarray(u, dtype=float), u_max)
    return u / u_max if check_action_scale(scale) == "unit" else u


def action_entries(escape_trigger: bool, nominal: str, action_mode: str,
                   plan_used: bool) -> int:
    """Entries of one robot's action: 2, or 3 with the env's ``escape_trigger`` (the vote),
    which needs the escape controller (``nominal="escape"``) and actions that use its plan
    (sub-goals, or ``plan_used``: a hold or the scripted block a residual adds to)."""
    if not escape_trigger:
        return 2
    if nominal != "escape":
        raise ConfigError("escape_trigger starts the escape controller's escapes: set "
                          "nominal='escape'")
    if action_mode == "command" and not plan_used:
        raise ConfigError("escape_trigger's votes start the escape controller's escapes, "
                          "which these actions never use: set action_mode='subgoal', "
                          "scripted=True (a residual over it) or a hold")
    return 3


def with_no_vote(env, a: np.ndarray) -> np.ndarray:
    """Actions (N, 2) as ``env`` takes them: with its ``escape_trigger`` a third column of
    votes at the box's low end (no escape asked for), else ``a`` itself."""
    if not env.escape_trigger:
        return a
    bound = action_bound(env.limits.u_max, env.action_scale)
    return np.concatenate([a, np.full((len(a), 1), -bound)], axis=1)


def agent_index(index: Mapping[str, int], agent) -> int:
    """Robot index of ``agent`` or :class:`UnknownAgentError` naming it."""
    try:
        return index[agent]
    except (KeyError, TypeError):
        raise UnknownAgentError(
            f"unknown agent {agent!r}; agents are robot_0 .. robot_{len(index) - 1}"
        ) from None


def from_dict(actions, index: Mapping[str, int], dim: int = 2) -> np.ndarray:
    """Validated raw joint action (N, dim) float64 from ``{agent: (dim,) array}``; ``index``
    maps each agent to its robot, in robot order (``{"robot_0": 0, ...}``); ``dim`` is 2, or
    3 with the env's ``escape_trigger``.

    ``None`` or a missing agent means zero velocity (and a zero vote).
    """
    if not isinstance(actions, Mapping):
        raise InputError(f"actions must be a dict {{agent: ({dim},) array}}, got "
                         f"{type(actions).__name__}")
    if len(actions) == len(index):  # the usual case, every agent acts: one conversion
        try:
            u = np.array([actions[a] for a in index], dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            u = None  # an unknown agent, None, a bad shape or value: the checks below say which
        if u is not None and u.shape == (len(index), dim) and np.isfinite(u).all():
            return u
    u = np.zeros((len(index), dim))
    for agent, a in actions.items():
        i = agent_index(index, agent)
        if a is None:
            continue
        try:
            a = np.asarray(a, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"action of {agent} must be numeric, got {a!r}") from None
        if a.shape != (dim,):
            raise InputError(f"action of {agent} must have shape ({dim},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"action of {agent} has a non-finite entry: {a.tolist()}")
        u[i] = a
    return u


def from_array(action, n: int, dim: int = 2) -> np.ndarray:
    """Validated raw joint action (N, dim) float64 from a (dim N,) or (N, dim) array."""
    try:
        a = np.asarray(action, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"action must be numeric, got {action!r}") from None
    if a.shape not in ((dim * n,), (n, dim)):
        raise InputError(f"action must have shape ({dim * n},) or ({n}, {dim}), got "
                         f"{a.shape}")
    a = a.reshape(n, dim)
    if not np.all(np.isfinite(a)):
        robot = int(np.argwhere(~np.isfinite(a))[0, 0])
        raise InputError(f"action has a non-finite entry at robot {robot}")
    return a


def hold_share(d: np.ndarray, fade: float) -> np.ndarray:
    """The share (...,) of each robot's correction that applies under ``hold_in_region`` at
    region distances ``d`` (...,): 0 within ``SUCCESS_TOL``, else 1; with ``hold_fade`` f > 0,
    ``(d - SUCCESS_TOL) / f`` clipped to [0, 1] (:func:`through_nominal`; the batched env's
    controllers, ``envs.batch_nominal``, for every copy at once)."""
    from ..world.success import SUCCESS_TOL

    if fade > 0:
        return np.clip((d - SUCCESS_TOL) / fade, 0.0, 1.0)
    return (d > SUCCESS_TOL).astype(float)


def subgoal_offsets(a: np.ndarray, bound, subgoal_range: float) -> np.ndarray:
    """The sub-goal offsets (..., 2) m of actions ``a`` (..., 2): ``subgoal_range`` times the
    action clipped to the box ``bound`` (float32), over the bound."""
    return subgoal_range * np.clip(a, -bound, bound) / bound


def through_nominal(env, a: np.ndarray, plan: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The joint velocity (N, 2) m/s of the validated actions ``a`` (N, dim) of ``env`` (a
    ``LOSCoordinationEnv`` with its nominal controller) where the controller is involved:
    ``action_mode="subgoal"`` (the controller toward its ``plan`` = (targets, waypoints)
    moved by ``subgoal_range`` times the clipped action) and/or ``hold_in_region`` (a robot
    within ``SUCCESS_TOL`` of its task region gets the controller's own command; with
    ``hold_fade`` f > 0 the correction, action minus the controller's command or the sub-goal
    offset, is scaled by ``(d - SUCCESS_TOL) / f`` clipped to [0, 1] at region distance d)
    and/or ``hold_escape`` (no robot's correction applies while the escape controller's plan
    of this state escapes a stall) and/or ``escape_trigger`` (a third column: the team's
    mean vote, clipped to the box, above 0 asks the escape controller for an escape at the
    next step)."""
    policy, world = env._scripted_policy, env._require_world("step()")
    targets, waypoints = plan
    bound = env.action_spaces[env.possible_agents[0]].high[0]  # the box (float32)
    if env.escape_trigger:
        if np.clip(a[:, 2], -bound, bound).mean() > 0.0:
            policy.request()
        a = np.ascontiguousarray(a[:, :2])
    keep = None  # the share (N,) of each robot's correction that applies
    if env.hold_escape and getattr(policy, "escaping", False):
        keep = np.zeros(len(a))
    elif env.hold_in_region:
        keep = hold_share(env.region_distances(), env.hold_fade)
    if env.action_mode == "command":  # a hold
        u = _kernels().clip_saturate(a, *env._velocity_map)
        if keep is not None and (held := keep < 1.0).any():
            nominal = policy.command(world, targets, waypoints)
            u[held] = nominal[held] + keep[held, None] * (u[held] - nominal[held])
        return u
    off = subgoal_offsets(a, bound, env.subgoal_range)
    if keep is not None:
        off = off * keep[:, None]
    return policy.command(world, targets + off, waypoints + off)
