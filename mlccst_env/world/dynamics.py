"""Robot dynamics: single integrator and unicycle (through the single-integrator mapping).

Both models are driven by a planar velocity command ``u`` (N, 2) for each robot's *controlled
point*, which is the point the simulator reports as the robot's position:

- :class:`SingleIntegrator`: ``x+ = x + dt u``.
- :class:`Unicycle`: state (body centre c, heading theta); the controlled point is the
  look-ahead point ``p = c + l (cos theta, sin theta)`` at projection distance ``l``. The body
  is Euler integrated with the heading of the start of the step,
  ``c+ = c + dt v h(theta)``, ``theta+ = theta + dt omega``, with the single-integrator map
  (``n`` the unit normal of the heading)

      v = u . h,   dtheta = arcsin(dt (u . n) / l),   omega = dtheta / dt.

  So the *body* moves exactly ``dt (u . h) h``, linear in u for the current heading: that is
  what the shield's rows on the bodies use, and why they are exact in discrete time. The
  look-ahead point lands on ``p + dt u - l (1 - cos dtheta) h``: exact sideways, at most
  ``l (1 - cos arcsin(dt u_max / l)) = 0.44 mm`` short along the heading with the defaults.
  (Adding that term to v instead would put the point exactly on ``p + dt u``, but then the
  body would also move forward whenever the robot turns, so a robot pressed against another
  could not turn in place.) The angular speed is clipped to ``max_angular_velocity``; with the
  defaults (l = 0.05 m, dt = 0.033 s, |u| <= 0.2 m/s) the clip is never active because
  ``arcsin(dt u_max / l) / dt = 4.0 rad/s < 4.5 rad/s``. When it is,
  :attr:`Unicycle.last_clipped` says so; the body still moves exactly ``dt (u . h) h``.

The unicycle's figures are computed by the compiled kernels of
:mod:`mlccst_env.kernels.unicycle` (the one definition the env, the filter and the batched
env share; tested against these formulas in numpy).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..geometry import _kernels, _points

__all__ = ["DYNAMICS", "Dynamics", "SingleIntegrator", "Unicycle", "make_dynamics"]

#: names accepted wherever a dynamics model is chosen (env, CLI, configs)
DYNAMICS = ("single_integrator", "unicycle")


class Dynamics:
    """Interface: ``step(positions, headings, u, dt) -> (positions, headings)``.

    ``positions`` are the controlled points; the robots' bodies, where they collide and carry
    their radios, are :meth:`body_centers` (the same points for the single integrator).
    """

    name: str = "dynamics"
    #: distance l from the body centre to the controlled point (0: they coincide)
    projection_distance: float = 0.0

    def step(self, positions, headings, u, dt):  # pragma: no cover - interface
        raise NotImplementedError

    def body_centers(self, positions, headings):
        """Centers of the robots' bodies (N, 2); equal to the positions unless overridden."""
        return positions

    def controlled_points(self, bodies, headings):
        """Inverse of :meth:`body_centers`: the controlled points of bodies (N, 2)."""
        return bodies



@dataclass(frozen=True)
class SingleIntegrator(Dynamics):
    """x+ = x + dt u."""

    name: str = "single_integrator"

    def step(self, positions, headings, u, dt):
        return positions + dt * u, headings


@dataclass
class Unicycle(Dynamics):
    """Unicycle driven through the exact discrete single-integrator mapping (module docstring).

    :param projection_distance: look-ahead distance l (m) of the controlled point.
    :param max_angular_velocity: |omega| limit (rad/s).
    """

    projection_distance: float = 0.05
    max_angular_velocity: float = 4.5
    name: str = "unicycle"
    last_clipped: int = field(default=0, compare=False)

    def __post_init__(self):
        if not self.projection_distance > 0:
            raise ConfigError(f"projection_distance must be > 0, got {self.projection_distance}")
        if not self.max_angular_velocity > 0:
            raise ConfigError(
                f"max_angular_velocity must be > 0, got {self.max_angular_velocity}"
            )

    def velocities(self, headings, u, dt):
        """(v (N,), omega (N,)) of the command ``u`` over one step (module docstring;
        compiled, :func:`mlccst_env.kernels.unicycle_velocities`)."""
        v, omega, self.last_clipped = _kernels().unicycle_velocities(
            _floats(headings), _points(u), float(dt), self.projection_distance,
            self.max_angular_velocity)
        return v, omega

    def step(self, positions, headings, u, dt):
        x, th, self.last_clipped = _kernels().unicycle_step(
            _points(positions), _floats(headings), _points(u), float(dt),
            self.projection_distance, self.max_angular_velocity)
        return x, th

    def body_centers(self, positions, headings):
        return _kernels().body_centers(_points(positions), _floats(headings),
                                       self.projection_distance)

    def controlled_points(self, bodies, headings):
        return _kernels().controlled_points(_points(bodies), _floats(headings),
                                            self.projection_distance)


def _floats(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).reshape(-1)


def make_dynamics(name: str | Dynamics, **kwargs) -> Dynamics:
    """Build dynamics by name: ``"single_integrator"`` or ``"unicycle"`` (kwargs passed on)."""
    if isinstance(name, Dynamics):
        return name
    if name == "single_integrator":
        if kwargs:
            raise ConfigError(f"single_integrator takes no options, got {sorted(kwargs)}")
        return SingleIntegrator()
    if name == "unicycle":
        return Unicycle(**kwargs)
    raise ConfigError(f"unknown dynamics {name!r}; choose from {', '.join(DYNAMICS)}")
