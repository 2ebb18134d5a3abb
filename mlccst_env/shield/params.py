"""The filter's own knobs: :class:`ShieldParams` (typed, frozen, validated).

The physical limits the filter enforces (``r_comm``, ``r_safe``, ``r_obs``, ``r_wall``,
``u_max``, ``dt``, ``spacing``) are not knobs: they belong to the world
(:class:`~mlccst_env.world.WorldLimits`) and are handed to the filter with the obstacles.
The old form that put them here, ``ShieldParams(r_comm=0.6)``, still works for a
deprecation period (a :class:`DeprecationWarning`; the filter picks the values up).

Defaults are chosen for the Robotarium scale and listed in the README's "Defaults" table.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .. import validation as V
from ..errors import ConfigError
from ..world.limits import LIMIT_NAMES, WorldLimits

__all__ = ["LOS_DERIVATIVES", "METHODS", "SPEED_LIMITS", "UNICYCLE_ROWS", "ShieldParams",
           "check_compatible",
           "resolve_limits", "split_params"]

METHODS = ("mlccst", "fixed", "mccst", "none")
SPEED_LIMITS = ("box", "polygon")
LOS_DERIVATIVES = ("paper", "exact")
UNICYCLE_ROWS = ("body", "body_direct", "inflate")


@dataclass(frozen=True)
class ShieldParams:
    """Knobs of :class:`~mlccst_env.shield.MLCCSTFilter`.

    :param gamma: class-K gain of every barrier row ``dh/dt + gamma h >= margin``. Together
        with the world's ``dt`` it must satisfy ``gamma * dt <= 1`` (checked where the two
        meet, in the filter): then the rows of the convex barriers (robot-robot,
        robot-obstacle, wall) are exact in discrete time, ``h(x + dt u) >= (1 - gamma dt) h(x)``.
    :param delta: LOS ellipsoid thickness (m), the semi-minor axis of the paper's MVEE. Each
        enforced edge uses ``min(delta, clearance_fraction * clearance)`` where clearance is the
        exact segment-to-obstacle distance, so an edge that is clear never has a sample inside
        its ellipsoid (the door trap) and is never penalised.
    :param clearance_fraction: see ``delta``; in (0, 1).
    :param speed_limit: ``"polygon"`` (default: an inscribed regular polygon with
        ``polygon_sides`` sides, within ``cos(pi/sides)`` of the disk, 98.1 % at 16 sides) or
        ``"box"`` (each component in +-u_max/sqrt(2): simple bounds, but only 63.7 % of the
        disk's area, so it slows diagonal-free motion by up to 29 %).
    :param polygon_sides: number of sides of the speed polygon (>= 4).
    :param solver: any installed qpsolvers solver name, ``"compiled"`` (``"auto"`` with the
        working-set QPs of up to 64 variables solved by the package's compiled dual active set,
        ``kernels.projection_qp``, daqp as its fallback: the same answers to ~1e-16 per call,
        1.03-1.13x faster calls at N = 8-64, ``benchmarks/bench_qp.py``; not the default because
        rollouts then differ from daqp's in the last digits, which seeded figures would show),
        or ``"auto"`` (default): daqp (dense
        dual active set) for QPs up to 400 variables, clarabel (sparse interior point) above.
        Chosen by measurement (``benchmarks/``): after the exact working-set reduction
        (``shield.qp.solve_active_set``) the QPs are small and dense, where daqp is fastest
        (2-3x clarabel and osqp, which also pay for sparse conversion), while at N = 1,024 the
        working set has ~1,000 rows and clarabel takes half of daqp's time. proxqp reports
        false primal infeasibility on these problems through qpsolvers' functional API and
        needs 10-60 ms at tight tolerances (``"proxqp"`` stays available and is driven through
        proxsuite's own API, see ``shield.qp.backends``).
    :param los_derivative: ``"paper"`` (Q treated as constant, the paper's row) or ``"exact"``
        (includes dQ/dt from the motion of both endpoints).
    :param los_margin: scale of the LOS rows' discrete-time margin
        ``m_los = los_margin (dt 2 u_max / delta_ij)^2`` (the curvature of h_los over one step).
    :param prune: drop rows the speed limit already implies (exact, see ``shield.qp``).
    :param verify: check the predicted next state exactly (collisions, range, occlusion of
        enforced edges) and scale the step back if a row's linearisation was not enough.
    :param max_backtracks: how many halvings of the step ``verify`` may try before zero velocity.
    :param unicycle_rows: how the rows protect unicycle *bodies* (the guarantees are owed to
        the body centres, not to the look-ahead points the controls move): ``"body"``
        (default, chosen by measurement, README "Design decisions"): every row is written on
        the body positions and their motion ``c+ = c + dt (u . h) h`` (linear in u for the
        current heading), projected from a sliding target (the same rows as if the bodies
        could move sideways) so that blocked robots turn; ``"body_direct"``: the same rows
        projected from the nominal itself (a robot whose nominal points straight at a
        neighbour stops); ``"inflate"`` (Robotarium's construction): safety, obstacle and
        wall rows on the look-ahead points with radii grown by ``2 l`` / ``l``, range and LOS
        rows on the bodies.
    :param recovery_speed: fraction of u_max at which a state that is already unsafe (robots
        closer than r_safe, inside or too near an obstacle, outside the workspace) is asked
        to recover along its violated barrier (``shield.recovery``).
    :param penalty: the paper's epsilon: weight of an edge with a sample inside its ellipsoid.
    :param slack_weight: weight of the slack of relaxed connectivity rows in the fallback QP.
    """

    gamma: float = 10.0
    delta: float = 0.05
    clearance_fraction: float = 0.9
    speed_limit: str = "polygon"
    polygon_sides: int = 16
    solver: str = "auto"
    los_derivative: str = "paper"
    los_margin: float = 1.0
    prune: bool = True
    verify: bool = True
    max_backtracks: int = 4
    unicycle_rows: str = "body"
    recovery_speed: float = 0.5
    penalty: float = -1e6
    slack_weight: float = 1e4

    def __post_init__(self):
        own = "ShieldParams"
        for name in ("gamma", "delta", "slack_weight"):
            object.__setattr__(self, name, V.number(own, name, getattr(self, name), low=0.0,
                                                    low_open=True))
        object.__setattr__(self, "clearance_fraction", V.number(
            own, "clearance_fraction", self.clearance_fraction, low=0.0, high=1.0,
            low_open=True, high_open=True))
        object.__setattr__(self, "los_margin", V.number(own, "los_margin", self.los_margin,
                                                        low=0.0))
        object.__setattr__(self, "penalty", V.number(own, "penalty", self.penalty, high=0.0,
                                                     high_open=True))
        V.choice(own, "speed_limit", self.speed_limit, SPEED_LIMITS)
        V.choice(own, "los_derivative", self.los_derivative, LOS_DERIVATIVES)
        V.choice(own, "unicycle_rows", self.unicycle_rows, UNICYCLE_ROWS)
        object.__setattr__(self, "recovery_speed", V.number(
            own, "recovery_speed", self.recovery_speed, low=0.0, high=1.0, low_open=True))
        V.integer(own, "polygon_sides", self.polygon_sides, low=4)
        V.integer(own, "max_backtracks", self.max_backtracks, low=0)
        V.boolean(own, "prune", self.prune)
        V.boolean(own, "verify", self.verify)
        if not isinstance(self.solver, str) or not self.solver:
            raise ConfigError(f"ShieldParams.solver must be a solver name, got {self.solver!r}")

    def __getattr__(self, name: str):  # only reached for names that are not fields
        if name in LIMIT_NAMES:
            raise AttributeError(
                f"ShieldParams no longer holds {name!r}, a world limit: read it from "
                f"WorldLimits (filter.limits.{name}, env.unwrapped.limits.{name})")
        raise AttributeError(f"'ShieldParams' object has no attribute {name!r}")

    @property
    def legacy_limits(self) -> dict[str, float]:
        """World limits given to this object in the deprecated form (empty normally)."""
        return dict(self.__dict__.get("_legacy_limits", {}))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None = None, **overrides) -> ShieldParams:
        """Build from a mapping; an unknown key raises :class:`ConfigError` naming it."""
        if values is not None and not isinstance(values, Mapping):
            raise ConfigError(f"shield parameters must be a mapping of name -> value, got "
                              f"{type(values).__name__} {values!r}")
        merged = dict(values or {}, **overrides)
        unknown = sorted(set(merged) - set(cls.field_names()) - set(LIMIT_NAMES))
        if unknown:
            raise ConfigError(
                f"unknown shield parameter(s) {unknown}; known: {', '.join(cls.field_names())}"
            )
        return cls(**merged)

    def replace(self, **changes) -> ShieldParams:
        out = ShieldParams.from_dict(self.to_dict(), **changes)
        if self.legacy_limits:
            object.__setattr__(out, "_legacy_limits", dict(self.legacy_limits,
                                                           **out.legacy_limits))
        return out

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_generated_init = ShieldParams.__init__


def _init(self, *args, **kwargs) -> None:
    legacy = {k: kwargs.pop(k) for k in LIMIT_NAMES if k in kwargs}
    _generated_init(self, *args, **kwargs)
    if legacy:
        warnings.warn(
            f"ShieldParams({', '.join(f'{k}=...' for k in legacy)}): world limits are no longer "
            "filter parameters; pass WorldLimits(...) as MLCCSTFilter(..., limits=...) (this "
            "form will be removed in 0.4)", DeprecationWarning, stacklevel=2)
        WorldLimits.from_dict(legacy)  # validate now, name the bad value
        if "dt" in legacy:
            check_compatible(self, WorldLimits.from_dict(legacy))
        object.__setattr__(self, "_legacy_limits", legacy)


ShieldParams.__init__ = _init  # type: ignore[method-assign]


def check_compatible(params: ShieldParams, limits: WorldLimits) -> None:
    """Raise :class:`ConfigError` unless ``gamma * dt <= 1`` (the discrete-time guarantee)."""
    if params.gamma * limits.dt > 1.0 + 1e-12:
        raise ConfigError(
            f"ShieldParams.gamma * dt must be <= 1 for the discrete-time guarantee, got "
            f"gamma={params.gamma}, dt={limits.dt} (gamma <= {1 / limits.dt:.3g})")


def split_params(values: Mapping[str, Any] | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a mixed mapping (``mlccst --param``, run configs) into (world limits, knobs).

    An unknown name raises :class:`ConfigError` listing both kinds.
    """
    if values is None:
        return {}, {}
    if not isinstance(values, Mapping):
        raise ConfigError(f"parameters must be a mapping of name -> value, got "
                          f"{type(values).__name__} {values!r}")
    knobs = set(ShieldParams.field_names())
    unknown = sorted(set(values) - knobs - set(LIMIT_NAMES))
    if unknown:
        raise ConfigError(f"unknown parameter(s) {unknown}; world limits: "
                          f"{', '.join(LIMIT_NAMES)}; shield parameters: "
                          f"{', '.join(ShieldParams.field_names())}")
    limits = {k: v for k, v in values.items() if k in LIMIT_NAMES}
    return limits, {k: v for k, v in values.items() if k in knobs}


def resolve_limits(limits: WorldLimits | Mapping[str, Any] | None,
                   legacy: Mapping[str, Any]) -> WorldLimits:
    """The filter's :class:`WorldLimits` from what it was given (new and deprecated forms)."""
    if limits is None:
        return WorldLimits.from_dict(legacy)
    if isinstance(limits, Mapping):
        limits = WorldLimits.from_dict(limits)
    if not isinstance(limits, WorldLimits):
        raise ConfigError(f"limits must be WorldLimits or a dict, got {type(limits).__name__}")
    if legacy:
        clash = {k: v for k, v in legacy.items() if getattr(limits, k) != float(v)}
        if clash:
            raise ConfigError(f"world limits given twice with different values: {clash} "
                              f"(deprecated form) vs limits={limits}")
    return limits
