"""Seeded workspace generator: :func:`generate` (one map) and :class:`MapGenerator` (its knobs).

``generate(seed, ...)`` returns a :class:`~mlccst_env.scenarios.Scenario` named
``"random:SEED"``, the same for the same seed and knobs in every process (one
``numpy.random.default_rng(seed)`` drives every draw). A map is drawn in this order, and a
draw that fails a check is redrawn from the same generator (so deterministically), the
reason counted in :attr:`GeneratedMap.redraws`:

1. **obstacles** (``obstacles``): each of a count drawn in the range is a ``kinds`` shape
   (:mod:`.shapes`: boxes, rotated boxes, convex polygons, L and U walls, door walls) placed
   uniformly, at least ``gap`` from every other obstacle and from the border (door walls span
   the workspace: they touch the border and their doors are the only gaps), up to 30 tries
   each (``obstacle_placement``);
2. **free space** connected at ``clearance`` on an occupancy grid (:mod:`.freespace`), one
   component (``free_space``);
3. **task regions**: subgroup sites in free space with margins - a circle's whole curve at
   least 2 r_obs + 2 cm from every obstacle and inside the shrunk workspace, a rendezvous
   site as far from them as its packed cluster reaches plus that margin - each next one a
   uniform gap of 3 r_safe ... 0.6 r_comm from an earlier one, regions disjoint by 3 r_safe
   (``sites``);
4. **start area**: a block of one box per subgroup (a grid of ``ceil(sqrt(M))`` columns, each
   box the smallest that holds twice its robots at the start sampler's spacing, at least
   0.16 m), obstacle-free with a 2 r_obs + 1 cm margin, away from the task regions and biased
   away from them (``start_area``);
5. **starts** drawn by the scenarios' own start sampler (:func:`.sampling.sample_start`:
   margins 2 r_safe, 2 r_obs, r_wall; LOS connected globally and per subgroup), up to 10
   draws (``start``);
6. **task configuration** as :func:`~mlccst_env.world.assign_targets` lays it out from those
   starts (``slots="holdable"``): LOS connected globally and within every subgroup with links
   at most (1 - SLOT_SLACK) r_comm (:func:`~mlccst_env.world.tasks.task_configuration_score`
   = 1; ``not_holdable``), every point of it in the shrunk workspace and at least 2 r_obs from
   every obstacle (the slots ``assign_targets`` accepts) and r_safe from the others
   (``task_configuration``).

Steps 3-6 are tried 4 times on one obstacle layout before the layout is redrawn;
``max_draws`` layouts, then :class:`~mlccst_env.errors.ScenarioError` names the reasons
(knobs that leave too little room). The starts are stored as explicit positions, so the
loader checks them again when the map is read back from TOML (:func:`.export.scenario_to_toml`).

Knobs (:class:`MapGenerator`; a range is ``(lo, hi)`` or one number):

==================  ======================  ==================================================
knob                default                 range / meaning
==================  ======================  ==================================================
``num_robots``      40                      ``num_subgroups`` ... 1000; split as evenly as
                                            possible, first subgroups get the remainder
``num_subgroups``   4                       1 ... 16
``behaviors``       ``None``                subgroup 0 rendezvous, the others circle (the
                                            paper's; the same for every map, so the
                                            observation's subgroup one-hot tells it);
                                            ``"random"``: drawn per map; or M names
``obstacles``       ``None``                count range 0 ... 64; ``None``: about one per
                                            2 m^2 to one per m^2 (3 ... 6 at the default size)
``size``            (3.2, 2.0)              workspace width, height (m), each 1 ... 100,
                                            centred on the origin (the paper's)
``kinds``           all of :data:`KINDS`    which shapes to draw from (uniformly)
``obstacle_size``   (0.2, 0.6)              extent of a free-standing shape (m), 0.05 ...
                                            half the smaller side (the default's top is
                                            capped there too)
``thickness``       (0.06, 0.15)            L / U / door wall thickness (m), 0.02 ... 0.5
``door_width``      (0.18, 0.3)             door width (m), 2 clearance + 2 cells ... 1
``gap``             0.2                     least obstacle-obstacle and obstacle-border
                                            distance (m), 2 clearance + 2 cells ... 1
``radius``          (0.15, 0.3)             circle radius (m), 0.05 ... a quarter of the
                                            smaller side (the default's top is capped
                                            there); raised where the even slots of a
                                            subgroup would be closer than 3 r_safe, and
                                            lowered where neighbouring ones would be
                                            farther than 0.9 of a holdable link
``clearance``       ``None`` (1.5 r_obs)    free-space clearance (m), r_obs ... 0.5
``limits``          ``WorldLimits()``       the maps' world limits
``max_draws``       100                     obstacle layouts before giving up, 1 ... 10000
==================  ======================  ==================================================
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .. import validation as V
from ..errors import ConfigError, ScenarioError
from ..geometry import Obstacles
from ..world.limits import WorldLimits
from ..world.tasks import (
    CLUSTER_SPACING,
    SLOT_SLACK,
    Behavior,
    _cluster,
    assign_targets,
    task_configuration,
    task_configuration_score,
)
from .freespace import free_space
from .sampling import sample_start
from .shapes import KINDS, door_wall, draw_shape
from .spec import Scenario, Subgroup, capacity

__all__ = ["GRID_CELL", "KINDS", "REASONS", "GeneratedMap", "MapGenerator", "generate",
           "parse_random"]

#: occupancy grid cell of the free-space check (m)
GRID_CELL = 0.02
#: why a draw is redrawn (the keys of :attr:`GeneratedMap.redraws`, in pipeline order)
REASONS = ("obstacle_placement", "free_space", "sites", "start_area", "start",
           "not_holdable", "task_configuration")
_PLACE_TRIES = 30   # placements per obstacle
_TASK_TRIES = 4     # task regions + start area + starts per obstacle layout
_START_DRAWS = 10   # start sampler draws (its max_tries) per start area
_SITE_MARGIN = 0.02  # extra obstacle clearance of the task regions (m)
_SITE_CANDIDATES = 128  # candidate sites drawn at once
_LINK = 0.75  # largest gap between two task regions, in r_comm
_MAX_COUNT = 64
#: 48 points on the unit circle (a circle region's curve is checked at them)
_RING = np.stack([np.cos(np.linspace(0, 2 * np.pi, 48, endpoint=False)),
                  np.sin(np.linspace(0, 2 * np.pi, 48, endpoint=False))], axis=1)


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
class GeneratedMap:
    """One generated map and how it was found: ``scenario``, ``seed``, ``draws`` (obstacle
    layouts drawn, the last one kept) and ``redraws`` (reason -> failed draws, every key of
    :data:`REASONS`)."""

    scenario: Scenario
    seed: int
    draws: int
    redraws: dict


@dataclass(frozen=True)
class MapGenerator:
    """The knobs of :func:`generate` (module docstring table), validated on construction;
    :meth:`generate` / :meth:`draw` make the map of a seed. The team size, subgroup count and
    workspace are the same for every map of a generator, so an env's spaces do not depend
    on the map."""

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
            count = (min(_MAX_COUNT, round(area / 2)), min(_MAX_COUNT, max(1, round(area))))
        lo, hi = _range("obstacles", count, 0, _MAX_COUNT, integer=True)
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
        """(columns, rows, box side) of the start area (module docstring, step 4)."""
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
    def generate(self, seed: int) -> Scenario:
        """The map of ``seed`` (an integer >= 0)."""
        return self.draw(seed).scenario

    def draw(self, seed: int) -> GeneratedMap:
        """The map of ``seed`` with its redraw counts (module docstring)."""
        if seed is None:
            raise ConfigError("generate: seed must be an integer >= 0, got None")
        seed = int(V.seed("generate", seed))  # type: ignore[arg-type]
        rng = np.random.default_rng(seed)
        redraws = dict.fromkeys(REASONS, 0)
        for k in range(self.max_draws):
            got = self._layout(rng, seed, redraws)
            if got is not None:
                return GeneratedMap(got, seed, k + 1, redraws)
        worst = ", ".join(f"{r}: {c}" for r, c in redraws.items() if c)
        raise ScenarioError(
            f"generate(seed={seed}): no valid map in {self.max_draws} obstacle layouts "
            f"(failed checks: {worst}); leave more room: fewer or smaller obstacles, a larger "
            f"size, fewer robots")

    # ------------------------------------------------------------------ pipeline
    def _layout(self, rng: np.random.Generator, seed: int, redraws: dict) -> Scenario | None:
        """One obstacle layout and up to ``_TASK_TRIES`` task / start draws on it."""
        obstacles = self._obstacles(rng)
        if obstacles is None:
            redraws["obstacle_placement"] += 1
            return None
        fs = free_space(obstacles, self.workspace, self.limits.r_wall, float(self.clearance),
                        GRID_CELL)
        if fs.components != 1:
            redraws["free_space"] += 1
            return None
        for _ in range(_TASK_TRIES):
            sc, why = self._task(rng, seed, obstacles)
            if sc is not None:
                return sc
            redraws[why] += 1
        return None

    def _obstacles(self, rng: np.random.Generator) -> Obstacles | None:
        lo, hi = self.obstacles
        count = int(rng.integers(lo, hi + 1))
        ws = self.workspace
        polys: list[np.ndarray] = []
        placed: list[Obstacles] = []  # each polygon on its own (validated once)
        walls = 0
        for _ in range(count):
            kind = self.kinds[int(rng.integers(len(self.kinds)))]
            if kind == "door" and walls:  # one door wall a map; another kind instead
                free = [k for k in self.kinds if k != "door"]
                if not free:
                    break
                kind = free[int(rng.integers(len(free)))]
            for _try in range(_PLACE_TRIES):
                pieces = self._place(kind, rng, ws)
                if pieces is not None and self._fits(pieces, placed):
                    polys.extend(pieces)
                    placed.extend(Obstacles.from_polygons([v]) for v in pieces)
                    walls += kind == "door"
                    break
            else:
                return None
        return Obstacles.from_polygons(polys)

    def _place(self, kind: str, rng: np.random.Generator, ws: np.ndarray
               ) -> list[np.ndarray] | None:
        t = float(rng.uniform(*self.thickness))
        if kind == "door":
            w, h = self.size
            vertical = bool(rng.random() < w / (w + h))  # walls across the longer side
            return door_wall(rng, ws, t, self.door_width, vertical)
        e = float(rng.uniform(*self.obstacle_size))
        v = draw_shape(kind, rng, e, t, self.gap)
        half = 0.5 * (v.max(axis=0) - v.min(axis=0))
        lo, hi = ws[0] + self.gap + half, ws[1] - self.gap - half
        if np.any(lo >= hi):
            return None
        return [v + rng.uniform(lo, hi)]

    def _fits(self, pieces: list[np.ndarray], placed: list[Obstacles]) -> bool:
        """The new pieces keep ``gap`` from every placed polygon (exact polygon distance: the
        pieces' edges clear the placed polygon, and neither lies inside the other), looking
        only at the placed polygons whose bounding box comes within ``gap``."""
        p = np.concatenate(pieces)
        q = np.concatenate([np.roll(v, -1, axis=0) for v in pieces])
        lo, hi = p.min(axis=0) - self.gap, p.max(axis=0) + self.gap
        for poly in placed:
            plo, phi = poly.bounds()
            if np.any(plo[0] > hi) or np.any(phi[0] < lo):
                continue
            if poly.segment_clearance(p, q, cap=self.gap).min() < self.gap:
                return False
            if poly.contains(p[:1])[0] or any(_inside(poly.vertices[:1], v)[0]
                                               for v in pieces):
                return False
        return True

    def _task(self, rng: np.random.Generator, seed: int, obstacles: Obstacles
              ) -> tuple[Scenario | None, str]:
        """Task regions, start area, starts and the task configuration on ``obstacles``:
        (scenario, "") or (None, reason)."""
        m, counts, lim = self.num_subgroups, self.counts, self.limits
        if self.behaviors == "random":
            kinds = list(Behavior)
            behaviors = tuple(kinds[int(i)] for i in rng.integers(len(kinds), size=m))
        else:
            behaviors = self.behaviors
        regions = self._regions(rng, obstacles, behaviors, counts)
        if regions is None:
            return None, "sites"
        sites, radii, reach = regions
        boxes = self._start_boxes(rng, obstacles, sites, reach)
        if boxes is None:
            return None, "start_area"
        name = f"random:{seed}"
        ws = self.workspace
        subs = tuple(Subgroup(b, sites[k], counts[k], radii[k] or None, None, boxes[k])
                     for k, b in enumerate(behaviors))
        draft = Scenario(name, ws, obstacles, subs, lim, max_tries=_START_DRAWS)
        try:
            x = sample_start(draft, rng)
        except ScenarioError:
            return None, "start"
        starts = np.split(x, np.cumsum(counts)[:-1])
        final = Scenario(name, ws, obstacles, tuple(
            Subgroup(g.behavior, g.site, g.count, g.radius, p, None)
            for g, p in zip(subs, starts, strict=True)), lim)
        # the even layout must be holdable as it stands: assign_targets("holdable") then
        # keeps it without its (costly) search, and the check is the one it runs
        config = task_configuration(final, assign_targets(final, x, "even"))
        if task_configuration_score(final, config) != 1:
            return None, "not_holdable"
        lo, hi = final.inner_workspace
        ok = np.all((config >= lo) & (config <= hi)) and (
            not obstacles.num_polygons or obstacles.distance(config).min() >= 2 * lim.r_obs)
        if not ok or len(cKDTree(config).query_pairs(lim.r_safe)):
            return None, "task_configuration"
        held = task_configuration(final, assign_targets(final, x, "holdable"))
        if task_configuration_score(final, held) != 1:  # pragma: no cover - the same layout
            return None, "not_holdable"
        return final, ""

    def _regions(self, rng: np.random.Generator, obstacles: Obstacles, behaviors, counts
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Sites (M, 2), circle radii (M,) (0 for rendezvous) and region reach (M,) (module
        docstring, step 3), or None."""
        lim = self.limits
        m = self.num_subgroups
        margin = 2 * lim.r_obs + _SITE_MARGIN
        lo, hi = self.workspace[0] + lim.r_wall, self.workspace[1] - lim.r_wall
        radii, reach = np.zeros(m), np.zeros(m)
        for k, b in enumerate(behaviors):
            n = counts[k]
            if b is Behavior.CIRCLE:
                # neighbouring even slots 3 r_safe apart at least, and at most 0.9 of a
                # holdable link (so the circle's own layout can be held)
                chord = 2 * math.sin(math.pi / n) if n >= 2 else 1.0
                r_min = 1.5 * lim.r_safe / chord * 2 if n >= 2 else 0.0
                r_max = 0.9 * (1 - SLOT_SLACK) * lim.r_comm / chord
                r_lo, r_hi = self.radius
                r_hi = max(min(r_hi, r_max), r_lo)
                radii[k] = reach[k] = rng.uniform(max(r_lo, r_min), max(r_hi, r_min))
            else:
                pts = _cluster(np.zeros(2), n, CLUSTER_SPACING * lim.r_safe)
                reach[k] = float(np.linalg.norm(pts, axis=1).max())
        sites = np.zeros((m, 2))
        for k in range(m):
            c = _SITE_CANDIDATES
            if k == 0:
                cand = rng.uniform(lo, hi, size=(c, 2))
            else:
                j = rng.integers(k, size=c)
                ang = rng.uniform(0, 2 * np.pi, size=c)
                gap = rng.uniform(3 * lim.r_safe, _LINK * lim.r_comm, size=c)
                d = reach[j] + reach[k] + gap
                cand = sites[j] + d[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
            room = reach[k] + margin
            ok = np.all((cand >= lo + room) & (cand <= hi - room), axis=1)
            if k:
                sep = np.linalg.norm(cand[:, None] - sites[None, :k], axis=2)
                ok &= np.all(sep >= reach[None, :k] + reach[k] + 3 * lim.r_safe, axis=1)
            idx = np.flatnonzero(ok)
            if k == 0 and len(idx):  # the first region where there is most room around it
                wall = np.minimum(cand[idx] - lo, hi - cand[idx]).min(axis=1)
                space = np.minimum(wall, obstacles.distance(cand[idx], cap=1.0)
                                   if obstacles.num_polygons else wall)
                idx = idx[np.argsort(-space * rng.uniform(0.5, 1.0, size=len(idx)),
                                     kind="stable")]
            pick = self._first_clear(obstacles, cand, idx, radii[k], room, margin)
            if pick is None:
                return None
            sites[k] = pick
        return sites, radii, reach

    @staticmethod
    def _first_clear(obstacles: Obstacles, cand: np.ndarray, idx: np.ndarray, radius: float,
                     room: float, margin: float) -> np.ndarray | None:
        """The first candidate site ``cand[idx]`` whose region is clear of the obstacles (a
        circle's whole curve and its site by ``margin``, a rendezvous site by ``room``),
        looked at 16 at a time, or None."""
        if not obstacles.num_polygons:
            return cand[idx[0]] if len(idx) else None
        for part in np.array_split(idx, max(1, math.ceil(len(idx) / 16))):
            if not len(part):
                continue
            centre = obstacles.distance(cand[part], cap=room)
            if radius > 0:  # the whole disk clear, or else the curve sampled, and the site
                good = centre >= room
                rest = np.flatnonzero(~good & (centre >= margin))
                if len(rest):
                    pts = cand[part[rest], None] + radius * _RING[None]
                    d = obstacles.distance(pts.reshape(-1, 2), cap=margin)
                    good[rest] = d.reshape(len(rest), -1).min(axis=1) >= margin
            else:
                good = centre >= room
            if good.any():
                return cand[part[int(np.argmax(good))]]
        return None

    def _start_boxes(self, rng: np.random.Generator, obstacles: Obstacles, sites: np.ndarray,
                     reach: np.ndarray) -> np.ndarray | None:
        """Start boxes (M, 2, 2) of the start area (module docstring, step 4), or None."""
        lim = self.limits
        cols, rows, s = self._block_shape()
        if rng.random() < 0.5:
            cols, rows = rows, cols
        size = np.array([cols * s, rows * s])
        margin = 2 * lim.r_obs + 0.01
        lo = self.workspace[0] + lim.r_wall + margin
        hi = self.workspace[1] - lim.r_wall - margin - size
        c = 128
        corner = rng.uniform(lo, np.maximum(hi, lo), size=(c, 2))  # lower-left corners
        top = corner + size
        ok = np.ones(c, dtype=bool)
        # away from every task region: distance from the block to each site
        gap = np.linalg.norm(np.maximum(np.maximum(corner[:, None] - sites[None],
                                                   sites[None] - top[:, None]), 0), axis=2)
        ok &= np.all(gap >= reach[None] + 2 * lim.r_safe + margin, axis=1)
        if obstacles.num_polygons:
            x0, y0, x1, y1 = corner[:, 0], corner[:, 1], top[:, 0], top[:, 1]
            p = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1),
                          np.stack([x1, y1], 1), np.stack([x0, y1], 1)], axis=1)
            q = np.roll(p, -1, axis=1)
            clear = obstacles.segment_clearance(p.reshape(-1, 2), q.reshape(-1, 2), cap=margin)
            ok &= clear.reshape(c, 4).min(axis=1) >= margin
            v = obstacles.vertices
            inside = ((v[None, :, 0] > x0[:, None]) & (v[None, :, 0] < x1[:, None])
                      & (v[None, :, 1] > y0[:, None]) & (v[None, :, 1] < y1[:, None]))
            ok &= ~inside.any(axis=1)
        if not ok.any():
            return None
        far = np.linalg.norm(corner + size / 2 - sites.mean(axis=0), axis=1)
        score = np.where(ok, far * rng.uniform(0.6, 1.0, size=c), -np.inf)
        base = corner[int(np.argmax(score))]
        cells = rng.permutation(cols * rows)[: self.num_subgroups]
        ij = np.stack([cells % cols, cells // cols], axis=1).astype(float)
        lows = base + ij * s
        return np.stack([lows, lows + s], axis=1)


def _inside(x: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Bool (n,): points ``x`` (n, 2) strictly inside the polygon ``poly`` (V, 2) (crossing
    number over every edge at once; a point on an edge is never asked: the edges are apart)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    y = x[:, 1:2]
    crosses = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (y - a[None, :, 1]) / (b[None, :, 1] - a[None, :, 1])
    xc = a[None, :, 0] + t * (b[None, :, 0] - a[None, :, 0])
    return (np.count_nonzero(crosses & (x[:, 0:1] < xc), axis=1) % 2) == 1


def generate(seed: int, num_robots: int = 40, num_subgroups: int = 4, behaviors: Any = None,
             obstacles: Any = None, size: Any = (3.2, 2.0), **knobs) -> Scenario:
    """The generated map of ``seed`` (module docstring; ``knobs``: the other fields of
    :class:`MapGenerator`, ``limits`` a :class:`~mlccst_env.world.WorldLimits` or a dict)."""
    if isinstance(knobs.get("limits"), dict):
        knobs["limits"] = WorldLimits.from_dict(knobs["limits"])
    return MapGenerator(num_robots, num_subgroups, behaviors, obstacles, size,
                        **knobs).generate(seed)


def parse_random(spec: Any) -> tuple[bool, int | None]:
    """``"random"`` -> (True, None) (a new map per episode); ``"random:S"`` -> (True, S) (map
    S); anything else -> (False, None). A bad seed is a :class:`ScenarioError`."""
    if not isinstance(spec, str) or not (spec == "random" or spec.startswith("random:")):
        return False, None
    if spec == "random":
        return True, None
    text = spec[len("random:"):]
    if not text.isdigit():
        raise ScenarioError(f"scenario {spec!r}: 'random:SEED' needs an integer seed >= 0, "
                            f"got {text!r}")
    return True, int(text)
