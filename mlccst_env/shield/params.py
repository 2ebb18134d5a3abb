"""Typed, validated parameters of the MLCCST filter.

Every default lives here, chosen for the Robotarium scale (3.2 m x 2 m arena, dt = 0.033 s,
speed limit 0.2 m/s) and listed in the README's "Defaults" table.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError

__all__ = ["ShieldParams", "METHODS", "SPEED_LIMITS", "LOS_DERIVATIVES"]

METHODS = ("mlccst", "fixed", "mccst", "none")
SPEED_LIMITS = ("box", "polygon")
LOS_DERIVATIVES = ("paper", "exact")


@dataclass(frozen=True)
class ShieldParams:
    """Parameters of :class:`~mlccst_env.shield.MLCCSTFilter`.

    :param r_comm: communication range R_c (m): an edge exists within it (true range; the
        range rows keep enforced edges inside it at every *simulated* step, see ``dt``).
    :param r_safe: minimum robot-robot center distance R_s (m); the paper's 0.04 m.
    :param r_obs: minimum exact distance from a robot to any obstacle (m). The sample rows use
        the inflated radius ``sqrt(r_obs^2 + (spacing/2)^2)`` so the exact distance to the
        polygon edges, not only to the samples, stays >= r_obs.
    :param r_wall: minimum distance to the workspace border (m) (linear rows, exact).
    :param gamma: class-K gain of every barrier row ``dh/dt + gamma h >= margin``. Must satisfy
        ``gamma * dt <= 1``: then the rows of the convex barriers (robot-robot, robot-obstacle,
        wall) are exact in discrete time, ``h(x + dt u) >= (1 - gamma dt) h(x) >= 0``.
    :param delta: LOS ellipsoid thickness (m), the semi-minor axis of the paper's MVEE. Each
        enforced edge uses ``min(delta, clearance_fraction * clearance)`` where clearance is the
        exact segment-to-obstacle distance, so an edge that is clear never has a sample inside
        its ellipsoid (the door trap) and is never penalised.
    :param clearance_fraction: see ``delta``; in (0, 1).
    :param u_max: speed limit |u_i| <= u_max (m/s).
    :param speed_limit: ``"polygon"`` (default: an inscribed regular polygon with
        ``polygon_sides`` sides, within ``cos(pi/sides)`` of the disk, 98.1 % at 16 sides) or
        ``"box"`` (each component in +-u_max/sqrt(2): simple bounds, but only 63.7 % of the
        disk's area, so it slows diagonal-free motion by up to 29 %).
    :param polygon_sides: number of sides of the speed polygon (>= 4).
    :param solver: any installed qpsolvers solver name, or ``"auto"`` (default): daqp (dense
        dual active set) for QPs up to 400 variables, clarabel (sparse interior point) above.
        Chosen by measurement (``benchmarks/``): after the exact working-set reduction
        (``shield.qp.solve_active_set``) the QPs are small and dense, where daqp is fastest
        (2-3x clarabel and osqp, which also pay for sparse conversion), while at N = 1,024 the
        working set has ~1,000 rows and clarabel takes half of daqp's time. proxqp reports
        false primal infeasibility on these problems through qpsolvers' functional API and
        needs 10-60 ms at tight tolerances (``"proxqp"`` stays available and is driven through
        proxsuite's own API, see ``shield.qp``).
    :param spacing: obstacle boundary sample spacing (m).
    :param dt: control period (s) the discrete-time margins are sized for.
    :param los_derivative: ``"paper"`` (Q treated as constant, the paper's row) or ``"exact"``
        (includes dQ/dt from the motion of both endpoints).
    :param los_margin: scale of the LOS rows' discrete-time margin
        ``m_los = los_margin (dt 2 u_max / delta_ij)^2`` (the curvature of h_los over one step).
    :param prune: drop rows the speed limit already implies (exact, see ``shield.qp``).
    :param verify: check the predicted next state exactly (collisions, range, occlusion of
        enforced edges) and scale the step back if a row's linearisation was not enough.
    :param max_backtracks: how many halvings of the step ``verify`` may try before zero velocity.
    :param penalty: the paper's epsilon: weight of an edge with a sample inside its ellipsoid.
    :param slack_weight: weight of the slack of relaxed connectivity rows in the fallback QP.
    """

    r_comm: float = 0.5
    r_safe: float = 0.04
    r_obs: float = 0.04
    r_wall: float = 0.02
    gamma: float = 10.0
    delta: float = 0.05
    clearance_fraction: float = 0.9
    u_max: float = 0.2
    speed_limit: str = "polygon"
    polygon_sides: int = 16
    solver: str = "auto"
    spacing: float = 0.02
    dt: float = 0.033
    los_derivative: str = "paper"
    los_margin: float = 1.0
    prune: bool = True
    verify: bool = True
    max_backtracks: int = 4
    penalty: float = -1e6
    slack_weight: float = 1e4

    def __post_init__(self):
        positive = ("r_comm", "r_safe", "r_obs", "gamma", "delta", "u_max", "spacing", "dt")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"ShieldParams.{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.r_wall) and self.r_wall >= 0):
            raise ConfigError(f"ShieldParams.r_wall must be >= 0, got {self.r_wall!r}")
        if self.r_safe >= self.r_comm:
            raise ConfigError(
                f"ShieldParams.r_safe ({self.r_safe}) must be smaller than r_comm ({self.r_comm})"
            )
        if self.gamma * self.dt > 1.0 + 1e-12:
            raise ConfigError(
                f"ShieldParams.gamma * dt must be <= 1 for the discrete-time guarantee, got "
                f"gamma={self.gamma}, dt={self.dt} (gamma <= {1 / self.dt:.3g})"
            )
        if not 0 < self.clearance_fraction < 1:
            raise ConfigError(
                f"ShieldParams.clearance_fraction must be in (0, 1), got {self.clearance_fraction}"
            )
        if self.speed_limit not in SPEED_LIMITS:
            raise ConfigError(
                f"ShieldParams.speed_limit must be one of {SPEED_LIMITS}, got {self.speed_limit!r}"
            )
        if not (isinstance(self.polygon_sides, int) and self.polygon_sides >= 4):
            raise ConfigError(
                f"ShieldParams.polygon_sides must be an int >= 4, got {self.polygon_sides!r}"
            )
        if self.los_derivative not in LOS_DERIVATIVES:
            raise ConfigError(
                f"ShieldParams.los_derivative must be one of {LOS_DERIVATIVES}, "
                f"got {self.los_derivative!r}"
            )
        if not isinstance(self.solver, str) or not self.solver:
            raise ConfigError(f"ShieldParams.solver must be a solver name, got {self.solver!r}")
        if not (isinstance(self.max_backtracks, int) and self.max_backtracks >= 0):
            raise ConfigError(
                f"ShieldParams.max_backtracks must be an int >= 0, got {self.max_backtracks!r}"
            )
        if not (math.isfinite(self.los_margin) and self.los_margin >= 0):
            raise ConfigError(f"ShieldParams.los_margin must be >= 0, got {self.los_margin!r}")
        if not self.penalty < 0:
            raise ConfigError(f"ShieldParams.penalty must be < 0, got {self.penalty}")

    # ------------------------------------------------------------------ derived quantities
    @property
    def r_obs_samples(self) -> float:
        """Radius kept from each boundary sample so the exact edge distance stays >= r_obs."""
        return math.sqrt(self.r_obs**2 + (0.5 * self.spacing) ** 2)

    @property
    def pair_speed(self) -> float:
        """Largest |u_i - u_j| the speed limit allows (2 u_max)."""
        return 2.0 * self.u_max

    @property
    def range_margin(self) -> float:
        """Constant on the range rows, ``dt (2 u_max)^2``: bounds the dropped O(dt^2) term."""
        return self.dt * self.pair_speed**2

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None = None, **overrides) -> ShieldParams:
        """Build from a mapping; an unknown key raises :class:`ConfigError` naming it."""
        merged = dict(values or {}, **overrides)
        unknown = sorted(set(merged) - set(cls.field_names()))
        if unknown:
            raise ConfigError(
                f"unknown shield parameter(s) {unknown}; known: {', '.join(cls.field_names())}"
            )
        return cls(**merged)

    def replace(self, **changes) -> ShieldParams:
        return ShieldParams.from_dict(dataclasses.asdict(self), **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
