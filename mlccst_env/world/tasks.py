"""Per-robot task targets of a scenario's subgroups: :func:`assign_targets`.

Biased rendezvous robots target their subgroup's site; circle-formation robots get fixed,
evenly spread slots on their circle, assigned once per episode from the start positions.
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ..scenarios import Scenario

__all__ = ["Behavior", "assign_targets"]


class Behavior(str, enum.Enum):
    """Task of a subgroup."""

    RENDEZVOUS = "rendezvous"
    CIRCLE = "circle"


def assign_targets(scenario: Scenario, positions: np.ndarray) -> np.ndarray:
    """Per-robot task target (N, 2): the site (rendezvous) or a fixed slot on the circle.

    Circle slots are spread evenly, ``site + r (cos phi_k, sin phi_k)`` with
    ``phi_k = phi_0 + 2 pi k / n``; robots of the subgroup are sorted by their angle around
    the site in ``positions`` and get slots in that order, with ``phi_0`` the circular mean of
    ``angle_(k) - 2 pi k / n`` (the rotation closest to the robots' angles).
    """
    x = np.asarray(positions, dtype=float)
    groups = scenario.groups
    targets = np.zeros_like(x)
    for g, sub in enumerate(scenario.subgroups):  # loop over subgroups
        idx = np.flatnonzero(groups == g)
        if sub.behavior is Behavior.RENDEZVOUS:
            targets[idx] = sub.site
            continue
        n = len(idx)
        rel = x[idx] - sub.site
        ang = np.arctan2(rel[:, 1], rel[:, 0])
        order = np.argsort(ang, kind="stable")
        step = 2 * np.pi * np.arange(n) / n
        diff = ang[order] - step
        phi0 = math.atan2(np.sin(diff).sum(), np.cos(diff).sum())
        phi = phi0 + step
        slots = sub.site + sub.radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        targets[idx[order]] = slots
    return targets
