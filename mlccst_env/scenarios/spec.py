"""What a scenario is: :class:`Behavior`, :class:`Subgroup` and :class:`Scenario` (frozen).

A scenario holds the workspace box, the obstacles, the subgroups with their tasks and start
specifications, and the :class:`~mlccst_env.world.WorldLimits` (communication range, safety
distances, speed limit, dt). Start states are drawn by :mod:`.sampling`; the built-ins live in
:mod:`.builtin`, the TOML loader in :mod:`.loader`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import TypeGuard

import numpy as np

from ..errors import ScenarioError
from ..geometry import Obstacles
from ..validation import is_int
from ..world.limits import WorldLimits, inner_box
from ..world.tasks import Behavior
from .sampling import check_start, sample_start

__all__ = ["MAX_COORDINATE", "Behavior", "Scenario", "Subgroup", "as_array", "as_box",
           "capacity"]

#: largest workspace coordinate magnitude (m): observations are float32, and distances and
#: rewards must stay finite
MAX_COORDINATE = 1e6


def as_array(value, key: str, shape: tuple) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (None = any length) or ScenarioError."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(
            f"{key} must be a numeric array of shape {shape}, got {value!r}") from None
    ok = a.ndim == len(shape) and all(
        s is None or s == d for s, d in zip(shape, a.shape, strict=False))
    if not ok:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ScenarioError(f"{key} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ScenarioError(f"{key} has non-finite entries")
    return a


def as_box(value, key: str) -> np.ndarray:
    """A (2, 2) box [lower-left, upper-right] with positive extent, or ScenarioError."""
    a = as_array(value, key, (2, 2))
    if not np.all(a[1] > a[0]):
        raise ScenarioError(f"{key} must be [[x0, y0], [x1, y1]] with x1 > x0 and y1 > y0, got "
                            f"{a.tolist()}")
    if np.abs(a).max() > MAX_COORDINATE:
        raise ScenarioError(f"{key} {a.tolist()} has a coordinate beyond +-{MAX_COORDINATE:g} m")
    return a


def _is_number(v) -> TypeGuard[float]:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def capacity(lo: np.ndarray, hi: np.ndarray, spacing: float) -> int:
    """Most points a box [lo, hi] can hold pairwise >= ``spacing`` apart (Groemer's bound for a
    convex domain: ``2 A / (sqrt 3 d^2) + P / (2 d) + 1``), so a larger count cannot be drawn."""
    w, h = np.maximum(np.asarray(hi, float) - np.asarray(lo, float), 0.0)
    return int(2.0 * w * h / (np.sqrt(3.0) * spacing**2) + (w + h) / spacing + 1.0)


@dataclass(frozen=True)
class Subgroup:
    """One subgroup's task and start specification.

    :param behavior: :class:`Behavior`.
    :param site: task site (2,).
    :param count: number of robots.
    :param radius: circle radius (m), circle formation only (``None`` for rendezvous).
    :param positions: explicit start positions (count, 2) or ``None`` (drawn in ``start``).
    :param start: start box (2, 2) [lower-left, upper-right] or ``None`` (the workspace).
    """

    behavior: Behavior
    site: np.ndarray
    count: int
    radius: float | None = None
    positions: np.ndarray | None = None
    start: np.ndarray | None = None

    def __post_init__(self):
        if not isinstance(self.behavior, Behavior):
            try:
                object.__setattr__(self, "behavior", Behavior(self.behavior))
            except ValueError:
                raise ScenarioError(
                    f"unknown behavior {self.behavior!r}; expected one of "
                    f"{[b.value for b in Behavior]}"
                ) from None
        radius = self.radius
        if self.behavior is Behavior.CIRCLE:
            if not (_is_number(radius) and math.isfinite(radius) and radius > 0):
                raise ScenarioError(f"a circle subgroup needs a finite radius > 0 (m), got "
                                    f"{radius!r}")
            object.__setattr__(self, "radius", float(radius))
        elif radius is not None:
            raise ScenarioError(f"a {self.behavior.value} subgroup takes no radius, got "
                                f"{radius!r}")
        if not (is_int(self.count) and self.count >= 1):
            raise ScenarioError(f"subgroup count must be an int >= 1, got {self.count!r}")
        shapes = {"site": (2,), "positions": (self.count, 2), "start": (2, 2)}
        for name, shape in shapes.items():
            v = getattr(self, name)
            if v is not None:
                if name == "positions" and np.ndim(v) == 2 and np.shape(v)[1] == 2 \
                        and len(v) != self.count:
                    raise ScenarioError(f"subgroup count = {self.count} but {len(v)} start "
                                        f"positions are given")
                v = np.array(as_array(v, name, shape), dtype=float)
                v.setflags(write=False)
                object.__setattr__(self, name, v)


@dataclass(frozen=True)
class Scenario:
    """A workspace with obstacles and M subgroups.

    Attributes: ``name``, ``workspace`` (2, 2) lower-left / upper-right, ``obstacles``,
    ``subgroups`` (tuple of :class:`Subgroup`), ``limits`` (:class:`WorldLimits`),
    ``max_tries`` (full start draws before giving up) and ``jitter`` (uniform perturbation of
    explicit start positions, m); derived ``dt``, ``num_robots``, ``num_subgroups``,
    ``groups`` (N,), ``sites``, ``radii``, ``inner_workspace``.
    """

    name: str
    workspace: np.ndarray
    obstacles: Obstacles
    subgroups: tuple[Subgroup, ...]
    limits: WorldLimits = field(default_factory=WorldLimits)
    max_tries: int = 200
    jitter: float = 0.0

    def __post_init__(self):
        if not isinstance(self.obstacles, Obstacles):
            raise ScenarioError(f"obstacles must be an Obstacles (Obstacles.from_polygons([...]) "
                                f"or Obstacles.empty()), got {type(self.obstacles).__name__}")
        if isinstance(self.subgroups, list):
            object.__setattr__(self, "subgroups", tuple(self.subgroups))
        if not isinstance(self.subgroups, tuple) or not all(
                isinstance(g, Subgroup) for g in self.subgroups):
            raise ScenarioError(f"subgroups must be a tuple of Subgroup, got "
                                f"{[type(g).__name__ for g in self.subgroups]!r}"
                                if isinstance(self.subgroups, tuple) else
                                f"subgroups must be a tuple of Subgroup, got "
                                f"{type(self.subgroups).__name__}")
        if not (is_int(self.max_tries) and self.max_tries >= 1):
            raise ScenarioError(f"max_tries must be an int >= 1, got {self.max_tries!r}")
        if not (_is_number(self.jitter) and math.isfinite(self.jitter) and self.jitter >= 0):
            raise ScenarioError(f"jitter must be a finite number >= 0 (m), got {self.jitter!r}")
        ws = as_box(self.workspace, "workspace").copy()
        ws.setflags(write=False)
        object.__setattr__(self, "workspace", ws)
        if not self.subgroups:
            raise ScenarioError("a scenario needs at least one subgroup")
        if not isinstance(self.limits, WorldLimits):
            raise ScenarioError(f"limits must be WorldLimits, got {type(self.limits).__name__}")
        self._check_layout()

    def _check_layout(self) -> None:
        """Refuse what cannot run: an empty shrunk workspace, a site outside it, a circle
        larger than the workspace, a start box outside it, more robots than can fit."""
        lo, hi = self.inner_workspace
        ws = self.workspace
        if not np.all(hi > lo):
            raise ScenarioError(f"the workspace {ws.tolist()} shrunk by r_wall="
                                f"{self.limits.r_wall} m is empty; lower r_wall or widen it")
        diagonal = float(np.linalg.norm(ws[1] - ws[0]))
        d = 2.0 * self.limits.r_safe  # the sampling margin (sampling.py)
        sampled = 0
        for k, g in enumerate(self.subgroups):
            where = f"subgroups[{k}]"
            if g.site.shape != (2,) or not np.all(np.isfinite(g.site)):
                raise ScenarioError(f"{where}.site must be a finite (x, y), got {g.site.tolist()}")
            if np.any(g.site < ws[0]) or np.any(g.site > ws[1]):
                raise ScenarioError(f"{where}.site {g.site.tolist()} is outside the workspace "
                                    f"{ws.tolist()}")
            if g.radius is not None and not g.radius <= diagonal:
                raise ScenarioError(f"{where}.radius = {g.radius!r} m is larger than the "
                                    f"workspace's diagonal ({diagonal:.4g} m): no circle slot "
                                    f"can be inside it")
            if g.positions is not None:
                continue
            region = ws if g.start is None else as_box(g.start, f"{where}.start")
            rlo, rhi = np.maximum(region[0], lo), np.minimum(region[1], hi)
            if not np.all(rhi > rlo):
                raise ScenarioError(f"{where}.start {region.tolist()} does not overlap the "
                                    f"workspace shrunk by r_wall ({[lo.tolist(), hi.tolist()]})")
            most = capacity(rlo, rhi, d)
            if g.count > most:
                raise ScenarioError(
                    f"{where}.count = {g.count}: at most {most} robots fit in its start region "
                    f"{[rlo.tolist(), rhi.tolist()]} at the sampling spacing 2 r_safe = {d:g} m")
            sampled += g.count
        most = capacity(lo, hi, d)
        if sampled > most:
            raise ScenarioError(f"{sampled} robots to draw: at most {most} fit in the workspace "
                                f"at the sampling spacing 2 r_safe = {d:g} m")

    @property
    def dt(self) -> float:
        """Control period (s), ``limits.dt``."""
        return self.limits.dt

    @property
    def num_robots(self) -> int:
        return int(sum(g.count for g in self.subgroups))

    @property
    def num_subgroups(self) -> int:
        return len(self.subgroups)

    @cached_property
    def groups(self) -> np.ndarray:
        """Subgroup label (N,) int64 of every robot, 0..M-1, robots ordered by subgroup
        (computed once: the env reads it every step; writable, because the compiled kernels
        are compiled for writable arrays - do not modify it)."""
        return np.repeat(np.arange(self.num_subgroups, dtype=np.int64),
                         [g.count for g in self.subgroups])

    @cached_property
    def sites(self) -> np.ndarray:
        """Task sites (M, 2) (read-only, computed once)."""
        return _frozen(np.stack([g.site for g in self.subgroups]))

    @cached_property
    def radii(self) -> np.ndarray:
        """Circle radius (M,) per subgroup, 0 for rendezvous (read-only, computed once)."""
        return _frozen(np.array([g.radius or 0.0 for g in self.subgroups]))

    @property
    def inner_workspace(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): the workspace shrunk by ``limits.r_wall``, where robots may be."""
        return inner_box(self.workspace, self.limits.r_wall)

    def with_num_robots(self, n: int) -> Scenario:
        """The same scenario with ``n`` robots split as evenly as possible over the subgroups."""
        m = self.num_subgroups
        if not (is_int(n) and n >= m):
            raise ScenarioError(f"num_robots must be an int >= {m} (one per subgroup), got {n!r}")
        if any(g.positions is not None for g in self.subgroups):
            if n == self.num_robots:  # its own size (an exported map loaded with its N)
                return self
            raise ScenarioError(
                f"scenario {self.name!r} has explicit start positions for "
                f"{self.num_robots} robots; num_robots={n} cannot change that (leave "
                f"num_robots out, or pass {self.num_robots})")
        counts = [n // m + (1 if k < n % m else 0) for k in range(m)]
        subs = tuple(
            Subgroup(g.behavior, g.site, c, g.radius, None, g.start)
            for g, c in zip(self.subgroups, counts, strict=True)
        )
        return Scenario(self.name, self.workspace, self.obstacles, subs, self.limits,
                        self.max_tries, self.jitter)

    def with_limits(self, **changes) -> Scenario:
        """The same scenario with some :class:`WorldLimits` changed (unknown name -> error)."""
        return Scenario(self.name, self.workspace, self.obstacles, self.subgroups,
                        self.limits.replace(**changes), self.max_tries, self.jitter)

    # ------------------------------------------------------------------ start states
    def check_positions(self, x: np.ndarray, strict: bool = False,
                        robots: np.ndarray | None = None) -> str | None:
        """Why positions are not a valid start, or ``None`` (see :func:`.sampling.check_start`)."""
        return check_start(self, x, strict, robots)

    def sample_positions(self, rng: np.random.Generator) -> np.ndarray:
        """A valid start (N, 2) drawn from ``rng`` (see :func:`.sampling.sample_start`)."""
        return sample_start(self, rng)
