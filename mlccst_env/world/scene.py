"""What a :class:`~mlccst_env.world.World` derives once per scenario, not once per episode:
the obstacle boundary samples, their k-d tree and compiled cell list, and the navigation
roadmap. :func:`scene` builds it lazily and keeps it on the scenario (every ``reset`` of an
env makes a new World of the same scenario, which then reuses it).
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from .navigation import Roadmap

if TYPE_CHECKING:  # pragma: no cover
    from ..scenarios import Scenario

__all__ = ["Scene", "scene"]


class Scene:
    """The static data of ``scenario`` (each part built on first use)."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario

    @cached_property
    def samples(self) -> np.ndarray:
        """Obstacle boundary samples (F, 2) at ``limits.spacing`` (read-only)."""
        s = self.scenario.obstacles.sample_boundary(self.scenario.limits.spacing)
        s.setflags(write=False)
        return s

    @cached_property
    def sample_tree(self) -> cKDTree:
        return cKDTree(self.samples)

    @cached_property
    def sample_grid(self) -> tuple:
        """The samples' cell list for the compiled k-nearest search
        (:func:`mlccst_env.kernels.sample_grid`)."""
        from .. import kernels

        return kernels.sample_grid(self.samples, 0.1)

    @cached_property
    def task_regions(self) -> tuple[np.ndarray, np.ndarray]:
        """The subgroups' sites (M, 2) and circle radii (M,) as writable float64 copies, the
        arguments of :func:`mlccst_env.kernels.task_distances` (the scenario's are
        read-only, which the compiled kernels would compile a second time for)."""
        return (np.array(self.scenario.sites, dtype=np.float64),
                np.array(self.scenario.radii, dtype=np.float64))

    @cached_property
    def roadmap(self) -> Roadmap:
        return Roadmap(self.scenario.obstacles, self.scenario.workspace)


def scene(scenario: Scenario) -> Scene:
    """The :class:`Scene` of ``scenario``, built once and kept on it."""
    cached = scenario.__dict__.get("_scene")
    if cached is None:
        cached = Scene(scenario)
        scenario.__dict__["_scene"] = cached  # frozen dataclass: a private cache entry
    return cached
