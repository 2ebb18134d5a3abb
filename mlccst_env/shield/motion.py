"""The robots' state in one filter call: :class:`RobotState` (controlled points, headings,
bodies) and how controls move the bodies.

The filter's controls u move the *controlled points* (the env's positions). The guarantees are
owed to the *bodies*: for the single integrator they are the same points; for the unicycle the
body is ``l`` behind the look-ahead point and moves along its heading, exactly
``c+ = c + dt (u . h) h`` (``world.dynamics``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry import _kernels
from ..world.dynamics import Dynamics

__all__ = ["RobotState", "check_headings"]


@dataclass(frozen=True)
class RobotState:
    """Points (N, 2), headings (N,) or None, bodies (N, 2), unit headings ``dirs`` (N, 2) or
    None (None: bodies are the points)."""

    points: np.ndarray
    headings: np.ndarray | None
    bodies: np.ndarray
    dirs: np.ndarray | None

    @classmethod
    def of(cls, points: np.ndarray, headings, dynamics: Dynamics) -> RobotState:
        """The state of ``points`` (validated) with ``headings`` (needed for unicycles)."""
        if dynamics.projection_distance == 0:
            return cls(points, None if headings is None else check_headings(headings, len(points)),
                       points, None)
        if headings is None:
            raise InputError("headings (N,) are needed to filter unicycles: "
                             "filt(x, u_hat, headings=theta)")
        th = check_headings(headings, len(points))
        k = _kernels()  # the compiled unicycle figures: the fast path's own bits
        return cls(points, th, dynamics.body_centers(points, th), k.heading_dirs(th))

    def body_velocity(self, u: np.ndarray) -> np.ndarray:
        """Velocity (N, 2) the bodies get from u (``h h^T u`` for unicycles, compiled)."""
        if self.dirs is None:
            return u
        return _kernels().body_velocity(self.dirs, np.ascontiguousarray(u, dtype=np.float64))

    def next_bodies(self, u: np.ndarray, dynamics: Dynamics, dt: float) -> np.ndarray:
        """Bodies (N, 2) after one step of u, by the exact dynamics."""
        if self.dirs is None:
            return self.points + dt * u
        th = self.headings if self.headings is not None else np.zeros(len(u))
        x, th_next = dynamics.step(self.points, th, u, dt)
        return dynamics.body_centers(x, th_next)


def check_headings(headings, n: int) -> np.ndarray:
    th = np.ascontiguousarray(headings, dtype=float)
    if th.shape != (n,):
        raise InputError(f"headings must have shape ({n},), got {th.shape}")
    if not np.all(np.isfinite(th)):
        bad = int(np.argmin(np.isfinite(th)))
        raise InputError(f"headings has a non-finite entry at index {bad}")
    return th
