"""The physical limits of a world, owned by the scenario: :class:`WorldLimits`.

They describe the robots and their radios, not the filter: the communication range, the
distances that count as a collision, the speed limit, the control period and the resolution
at which obstacle boundaries are sampled. The environment, the metrics and the filter all
read the same object; the filter's own knobs are :class:`~mlccst_env.shield.ShieldParams`.

Also here, the one definition of two quantities several modules need:
:func:`inner_box` (the workspace shrunk by ``r_wall``) and :func:`saturate` (a velocity scaled
back radially to the speed limit).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import validation as V
from ..errors import ConfigError

__all__ = ["LIMIT_NAMES", "WorldLimits", "inner_box", "saturate"]


@dataclass(frozen=True)
class WorldLimits:
    """Physical limits of the robots and the workspace (Robotarium scale by default).

    :param r_comm: communication range R_c (m): two robots communicate within it when the
        segment between them misses every obstacle (line of sight).
    :param r_safe: minimum robot-robot centre distance R_s (m); the paper's 0.04 m.
    :param r_obs: minimum exact distance from a robot to any obstacle (m).
    :param r_wall: minimum distance to the workspace border (m); the world clips positions to
        the workspace shrunk by it (:func:`inner_box`).
    :param u_max: speed limit |u_i| <= u_max (m/s).
    :param dt: control period (s).
    :param spacing: obstacle boundary sample spacing (m), used by the filter's barrier rows
        and the observations' nearest obstacle points.
    """

    r_comm: float = 0.5
    r_safe: float = 0.04
    r_obs: float = 0.04
    r_wall: float = 0.02
    u_max: float = 0.2
    dt: float = 0.033
    spacing: float = 0.02

    def __post_init__(self):
        for name in ("r_comm", "r_safe", "r_obs", "u_max", "dt", "spacing"):
            object.__setattr__(self, name, V.number("WorldLimits", name, getattr(self, name),
                                                    low=0.0, low_open=True))
        object.__setattr__(self, "r_wall", V.number("WorldLimits", "r_wall", self.r_wall,
                                                    low=0.0))
        if self.r_safe >= self.r_comm:
            raise ConfigError(f"WorldLimits.r_safe ({self.r_safe}) must be smaller than r_comm "
                              f"({self.r_comm})")

    # ------------------------------------------------------------------ derived quantities
    @property
    def pair_speed(self) -> float:
        """Largest |u_i - u_j| the speed limit allows (2 u_max)."""
        return 2.0 * self.u_max

    @property
    def r_obs_samples(self) -> float:
        """Radius kept from each boundary sample so the exact distance to the polygon edges
        (not only to the samples) stays >= r_obs: ``sqrt(r_obs^2 + (spacing/2)^2)``."""
        return math.sqrt(self.r_obs**2 + (0.5 * self.spacing) ** 2)

    # ------------------------------------------------------------------ construction
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None = None, **overrides) -> WorldLimits:
        """Build from a mapping; an unknown key raises :class:`ConfigError` naming it."""
        if values is not None and not isinstance(values, Mapping):
            raise ConfigError(f"world limits must be a mapping of name -> value, got "
                              f"{type(values).__name__} {values!r}")
        merged = dict(values or {}, **overrides)
        unknown = sorted(set(merged) - set(cls.field_names()))
        if unknown:
            raise ConfigError(f"unknown world limit(s) {unknown}; known: "
                              f"{', '.join(cls.field_names())}")
        return cls(**merged)

    def replace(self, **changes) -> WorldLimits:
        return WorldLimits.from_dict(self.to_dict(), **changes)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


LIMIT_NAMES: tuple[str, ...] = WorldLimits.field_names()


def inner_box(workspace: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo (2,), hi (2,)): the workspace box (2, 2) shrunk by ``margin`` on every side."""
    ws = np.asarray(workspace, dtype=float)
    return ws[0] + margin, ws[1] - margin


def saturate(u: np.ndarray, u_max: float) -> np.ndarray:
    """Scale each row of ``u`` (..., 2) down to norm ``<= u_max``, keeping its direction."""
    norm = np.linalg.norm(u, axis=-1, keepdims=True)
    return u * np.minimum(1.0, u_max / np.maximum(norm, 1e-300))
