"""The knobs of the map generator: :class:`MapGenerator`, validated on construction (their
defaults and ranges are the table of :mod:`.generate`); :meth:`MapGenerator.draw` runs the
pipeline of :mod:`.layout` on them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..world.limits import WorldLimits
from ..world.tasks import Behavior
from .layout import GRID_CELL, GeneratedMap, draw
from .shapes import KINDS
from .spec import Scenario, capacity

__all__ = ["FRESH_SEEDS", "MAX_OBSTACLES", "MapGenerator"]

#: the most obstacles a map may have (the ``obstacles`` knob's upper end)
MAX_OBSTACLES = 64
#: a fresh map's seed (``draw(None)``) is drawn from 0 ... FRESH_SEEDS - 1 (the range an
#: unseeded ``reset()`` of ``scenario="random"`` draws its map seed from)
FRESH_SEEDS = 2**63 - 1


def _range(name: str, v: Any, low: float, high: float, integer: bool = False,
           ordered: bool = True) -> tuple[float, float]:
    """(lo, hi) from one number or a pair, each in [low, high], lo <= hi (``ordered``)."""
    check = (lambda k, x: V.integer("generate", k, x, low=int(low), high=int(high))) \
        if integer else (lambda k, x: V.number("generate", k, x, low=low, high=high))
    if isinstance(v, (list, tuple, np.ndarray)):
        if len(v) != 2:
            raise ConfigError(f"generate.{name} must be a number or a (lo, hi) pair, got "
                              f"{v!r}")
        lo, hi = check(name, v[0]), check(name, v[1])
        if ordered and lo > hi:
            raise ConfigError(f"generate.{name} = {list(v)!r}: lo must not exceed hi")
        return lo, hi
    x = check(name, v)
    return x, x


@dataclass(frozen=True)
class MapGenerator:
    """The knobs of :func:`~.generate.generate` (the table of :mod:`.generate`), validated
    on construction; :meth:`generate` / :meth:`draw` make the map of a seed. The team size,
    subgroup count and workspace are the same for every map of a generator, so an env's
    spaces do not depend on the map."""

    num_robots: int = 40
    num_subgroups: int = 4
    behaviors: Any = None
    obstacles: Any = None
    size: Any = (3.2, 2.0)
    kinds: Any = KINDS
    obstacle_size: Any = None
    thickness: Any = (0.06, 0.15)
    door_width: Any = (0.18, 0.3)
    gap: float = 0.2
    radius: Any = None
    clearance: Any = None
    limits: WorldLimits = field(default_factory=WorldLimits)
    max_draws: int = 100

    def __new__(cls, *args: Any, **knobs: Any) -> MapGenerator:
        """An unknown knob is a :class:`ConfigError` naming it (and the knob it is a near
        miss of), before the dataclass's ``__init__`` would raise a bare ``TypeError``."""
        names = [f.name for f in fields(cls)]
        for name in knobs:
            if name not in names:
                raise V.unknown("generate", "knob", name, names)
        return super().__new__(cls)

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        if not isinstance(self.limits, WorldLimits):
            raise ConfigError(f"generate.limits must be WorldLimits, got {self.limits!r}")
        lim = self.limits
        m = V.integer("generate", "num_subgroups", self.num_subgroups, low=1, high=16)
        V.integer("generate", "num_robots", self.num_robots, low=m, high=1000)
        put("num_robots", int(self.num_robots))
        put("num_subgroups", m)
        if not isinstance(self.size, (list, tuple, np.ndarray)):
            raise ConfigError(f"generate.size must be a (width, height) pair in m, got "
                              f"{self.size!r}")
        w, h = _range("size", self.size, 1.0, 100.0, ordered=False)
        put("size", (w, h))
        put("behaviors", self._behaviors(self.behaviors, m))
        area = w * h
        count = self.obstacles
        if count is None:
            count = (min(MAX_OBSTACLES, round(area / 2)), min(MAX_OBSTACLES, max(1, round(area))))
        lo, hi = _range("obstacles", count, 0, MAX_OBSTACLES, integer=True)
        put("obstacles", (int(lo), int(hi)))
        kinds = (self.kinds,) if isinstance(self.kinds, str) else tuple(self.kinds)
        bad = [k for k in kinds if k not in KINDS]
        if bad or not kinds:
            raise ConfigError(f"generate.kinds must be a non-empty list of {', '.join(KINDS)}, "
                              f"got {list(kinds)!r}")
        put("kinds", tuple(dict.fromkeys(kinds)))
        c = 1.5 * lim.r_obs if self.clearance is None else V.number(
            "generate", "clearance", self.clearance, low=lim.r_obs, high=0.5)
        put("clearance", float(c))
        narrow = 2 * c + 2 * GRID_CELL
        small = min(w, h)
        size = (0.2, min(0.6, small / 2)) if self.obstacle_size is None else self.obstacle_size
        put("obstacle_size", _range("obstacle_size", size, 0.05, small / 2))
        put("thickness", _range("thickness", self.thickness, 0.02, 0.5))
        put("door_width", _range("door_width", self.door_width, narrow, 1.0))
        put("gap", V.number("generate", "gap", self.gap, low=narrow, high=1.0))
        radius = (0.15, min(0.3, small / 4)) if self.radius is None else self.radius
        put("radius", _range("radius", radius, 0.05, small / 4))
        put("max_draws", V.integer("generate", "max_draws", self.max_draws, low=1, high=10000))
        # the start block must fit the workspace (shrunk by r_wall and the obstacle margin)
        cols, rows, s = self._block_shape()
        room = np.array([w, h]) - 2 * (lim.r_wall + 2 * lim.r_obs)
        if max(cols, rows) * s > room.min() or min(cols, rows) * s > room.max():
            raise ConfigError(
                f"generate: {self.num_robots} robots in {m} subgroups need a start area of "
                f"{cols} x {rows} boxes of {s:.2f} m, larger than the {w:g} x {h:g} m "
                f"workspace; enlarge size or lower num_robots")

    @staticmethod
    def _behaviors(v: Any, m: int) -> Any:
        if v is None:
            return tuple([Behavior.RENDEZVOUS] + [Behavior.CIRCLE] * (m - 1))
        if v == "random":
            return "random"
        if isinstance(v, str) or not isinstance(v, Sequence) or len(v) != m:
            raise ConfigError(f"generate.behaviors must be None, 'random' or {m} behaviour "
                              f"names (one per subgroup), got {v!r}")
        try:
            return tuple(Behavior(b) for b in v)
        except ValueError:
            raise ConfigError(f"generate.behaviors: unknown behaviour in {list(v)!r}; "
                              f"expected {[b.value for b in Behavior]}") from None

    # ------------------------------------------------------------------ derived
    @property
    def workspace(self) -> np.ndarray:
        """The workspace (2, 2) every map of this generator has, centred on the origin."""
        w, h = self.size
        return np.array([[-w / 2, -h / 2], [w / 2, h / 2]])

    @property
    def counts(self) -> list[int]:
        """Robots per subgroup (as :meth:`Scenario.with_num_robots` splits them)."""
        n, m = self.num_robots, self.num_subgroups
        return [n // m + (1 if k < n % m else 0) for k in range(m)]

    def replace(self, **changes) -> MapGenerator:
        import dataclasses

        return dataclasses.replace(self, **changes)

    def _block_shape(self) -> tuple[int, int, float]:
        """(columns, rows, box side) of the start area (:mod:`.generate`, step 4)."""
        m = self.num_subgroups
        cols = math.ceil(math.sqrt(m))
        rows = math.ceil(m / cols)
        d = 2.0 * self.limits.r_safe
        need = math.ceil(2.5 * max(self.counts)) + 2
        s = 0.16
        while capacity(np.zeros(2), np.full(2, s), d) < need:
            s += 0.02
        return cols, rows, round(s, 2)

    # ------------------------------------------------------------------ public
    def generate(self, seed: int | None) -> Scenario:
        """The map of ``seed`` (an integer >= 0, or ``None``: a fresh map, :meth:`draw`)."""
        return self.draw(seed).scenario

    def draw(self, seed: int | None) -> GeneratedMap:
        """The map of ``seed`` with its redraw counts (:mod:`.generate`). ``seed=None``
        draws a fresh map, as numpy's ``default_rng(None)`` does: its seed S comes from the
        OS's entropy and is kept (``GeneratedMap.seed``, the name ``"random:S"``), so
        ``draw(S)`` gives the same map again."""
        seed = V.seed("generate", seed)
        if seed is None:
            seed = int(np.random.default_rng().integers(FRESH_SEEDS))
        return draw(self, seed)

