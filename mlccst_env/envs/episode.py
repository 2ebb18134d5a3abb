"""The observation blocks an env fills from its episode state, and the progress clock's tick.

One definition for the env's own step (:meth:`~.los_coordination.LOSCoordinationEnv.advance`)
and for the compiled advance of a batched env (:class:`~.batch.BatchAdvance`), which leaves
the progress clock and the escape controller's scripted block (Python state: the best mean
task distance, the controller's stall history) to :func:`fill_caller_blocks`.
"""

from __future__ import annotations

import numpy as np

from .observation import CLOCK_CAP, CLOCK_STEPS

__all__ = ["CLOCK_PROGRESS", "episode_blocks", "fill_caller_blocks", "tick_clock"]

#: the progress clock restarts when the team's mean task distance falls by this much (m)
CLOCK_PROGRESS = 0.005


def tick_clock(env, w) -> None:
    """After a step of ``w``: restart ``env``'s progress clock when the team's mean task
    distance fell by :data:`CLOCK_PROGRESS` below its best."""
    d_ave = w.mean_task_distance()
    if d_ave <= env._clock[0] - CLOCK_PROGRESS:
        env._clock = [d_ave, w.steps]


def _clock_block(env, w) -> np.ndarray:
    """The ``progress_clock`` block (N, 2): steps since the last progress / CLOCK_STEPS
    (clipped to CLOCK_CAP), and 1 while the nominal controller escapes a stall."""
    clock = min((w.steps - env._clock[1]) / CLOCK_STEPS, CLOCK_CAP)
    env._nominal_plan()  # the escape flag is of this state's plan
    out = np.empty((w.num_robots, 2))
    out[:, 0] = clock
    out[:, 1] = float(getattr(env._scripted_policy, "escaping", False))
    return out


def episode_blocks(env) -> dict:
    """The blocks ``env`` fills from its episode state (:data:`.observation.ENV_BLOCKS`:
    ``time_left``, ``in_region``, ``progress_clock``) as ``{name: (N, size)}``."""
    from ..world.success import SUCCESS_TOL

    w = env._require_world("observe")
    n, lay, out = w.num_robots, env.obs_layout, {}
    if lay.time_left:
        out["time_left"] = np.full(n, max(env.max_cycles - w.steps, 0) / env.max_cycles)
    if lay.in_region:
        inside = env.region_distances() <= SUCCESS_TOL
        out["in_region"] = np.stack([inside, np.full(n, inside.mean())], axis=1)
    if lay.progress_clock:
        out["progress_clock"] = _clock_block(env, w)
    return out


def fill_caller_blocks(env, obs: np.ndarray, scripted: bool) -> None:
    """After a compiled advance brought ``env`` up to date: tick its progress clock and write
    the blocks the kernel left (the progress clock; the scripted block when ``scripted``)
    into its observations ``obs`` (N, dim) float32, in place, as
    :func:`~.observation.build_observations` would."""
    w, lay = env.world, env.obs_layout
    if lay.progress_clock:
        tick_clock(env, w)
        obs[:, lay.slice("progress_clock")] = _clock_block(env, w)
    if scripted:
        obs[:, lay.slice("scripted")] = env._scripted_command() / w.limits.u_max
