"""Scenarios: workspace, obstacles, subgroups with their tasks, and seeded start positions.

A :class:`Scenario` is frozen configuration; :meth:`Scenario.sample_positions` draws a valid
start state from a generator. Load one with :func:`load_scenario` from a built-in name
(:func:`list_scenarios`) or a TOML file in the format of DESIGN.md section 5, extended by an
optional per-subgroup ``start = [[x0, y0], [x1, y1]]`` box (where ``count`` robots are drawn;
the workspace when absent).

Built-in ``paper`` scenario (the set-up of the paper's Fig. 1) and sampling defaults:

=============================  ===========================================================
quantity                       default
=============================  ===========================================================
workspace                      [-1.6, 1.6] x [-1.0, 1.0] m (Robotarium scale)
dt                             0.033 s
num_robots N                   40 (any N >= 4; split as evenly as possible, first groups
                               get the remainder)
subgroups M                    4
subgroup 0                     biased rendezvous at site 1 = (0.30, 0.00)
subgroup 1                     circle formation, radius 0.25, around site 2 = (0.70, 0.60)
subgroup 2                     circle formation, radius 0.25, around site 3 = (0.70, -0.60)
subgroup 3                     circle formation, radius 0.25, around site 4 = (1.25, 0.00)
start regions (x in            subgroup 1: y in [0.45, 0.85]; subgroup 0: [0.02, 0.42];
[-1.45, -0.75])                subgroup 3: [-0.42, -0.02]; subgroup 2: [-0.85, -0.45]
obstacles (boxes)              door column x in [-0.35, -0.05]: y in [-1.0, -0.45],
                               [-0.2, 0.2], [0.45, 1.0] (two doors 0.25 m wide, centred at
                               y = +-0.325); one box x in [0.6, 0.9], y in [-0.2, 0.2]
                               between the sites
shield parameters              :class:`~mlccst_env.shield.ShieldParams` defaults (r_comm 0.5,
                               r_safe 0.04, r_obs 0.04, r_wall 0.02, u_max 0.2 m/s, ...)
sampled start: spacing         pairwise >= 2 r_safe, exact obstacle distance >= 2 r_obs,
                               workspace border distance >= r_wall
explicit start: spacing        pairwise >= r_safe, obstacle distance >= r_obs, border >= r_wall
start connectivity             LOS graph (true r_comm, exact occlusion) connected globally and
                               within every subgroup
sampling attempts              ``max_tries`` = 200 full draws (10 when robots cannot be placed
                               at all), then :class:`ScenarioError` saying why
=============================  ===========================================================

The final configuration of ``paper`` can be LOS connected with r_comm = 0.5 (rendezvous
cluster - circles 2 and 3 - circle 4, around the right box), while subgroups heading for
different sites pass different doors, so straight edges between them cross the obstacles.
The ``scale`` family (:func:`scale_scenario`) grows the workspace with N at constant robot and
obstacle density for the scalability benchmarks.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from . import graph
from .errors import ConfigError, ScenarioError
from .geometry import Obstacles, box
from .shield.params import ShieldParams

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "Behavior",
    "Scenario",
    "Subgroup",
    "assign_targets",
    "list_scenarios",
    "load_scenario",
    "paper_scenario",
]

BUILTIN = ("paper", "scale")
RESERVED = ()


class Behavior(str, enum.Enum):
    """Task of a subgroup."""

    RENDEZVOUS = "rendezvous"
    CIRCLE = "circle"


def _box_arg(value, key: str) -> np.ndarray:
    a = _array(value, key, (2, 2))
    if not np.all(a[1] > a[0]):
        raise ScenarioError(f"{key} must be [[x0, y0], [x1, y1]] with x1 > x0 and y1 > y0, got "
                            f"{a.tolist()}")
    return a


def _array(value, key: str, shape: tuple) -> np.ndarray:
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
        if self.behavior is Behavior.CIRCLE and not (self.radius is not None and self.radius > 0):
            raise ScenarioError(f"a circle subgroup needs radius > 0, got {self.radius!r}")
        if not (isinstance(self.count, (int, np.integer)) and self.count >= 1):
            raise ScenarioError(f"subgroup count must be an int >= 1, got {self.count!r}")
        for name in ("site", "positions", "start"):
            v = getattr(self, name)
            if v is not None:
                v = np.array(v, dtype=float)
                v.setflags(write=False)
                object.__setattr__(self, name, v)


@dataclass(frozen=True)
class Scenario:
    """A workspace with obstacles and M subgroups (see the module docstring).

    Attributes: ``name``, ``workspace`` (2, 2) lower-left / upper-right, ``obstacles``,
    ``subgroups`` (tuple of :class:`Subgroup`), ``dt``, ``params`` (ShieldParams, ``params.dt``
    equals ``dt``), ``max_tries``; derived ``num_robots``, ``num_subgroups``, ``groups`` (N,).
    """

    name: str
    workspace: np.ndarray
    obstacles: Obstacles
    subgroups: tuple[Subgroup, ...]
    dt: float = 0.033
    params: ShieldParams = field(default_factory=ShieldParams)
    max_tries: int = 200
    jitter: float = 0.0

    def __post_init__(self):
        ws = np.array(self.workspace, dtype=float)
        ws.setflags(write=False)
        object.__setattr__(self, "workspace", ws)
        if not self.subgroups:
            raise ScenarioError("a scenario needs at least one subgroup")
        if abs(self.params.dt - self.dt) > 1e-12:
            object.__setattr__(self, "params", self.params.replace(dt=self.dt))

    @property
    def num_robots(self) -> int:
        return int(sum(g.count for g in self.subgroups))

    @property
    def num_subgroups(self) -> int:
        return len(self.subgroups)

    @property
    def groups(self) -> np.ndarray:
        """Subgroup label (N,) int of every robot, 0..M-1, robots ordered by subgroup."""
        return np.repeat(np.arange(self.num_subgroups), [g.count for g in self.subgroups])

    @property
    def sites(self) -> np.ndarray:
        """Task sites (M, 2)."""
        return np.stack([g.site for g in self.subgroups])

    @property
    def radii(self) -> np.ndarray:
        """Circle radius (M,) per subgroup, 0 for rendezvous."""
        return np.array([g.radius or 0.0 for g in self.subgroups])

    def with_num_robots(self, n: int) -> Scenario:
        """The same scenario with ``n`` robots split as evenly as possible over the subgroups."""
        m = self.num_subgroups
        if not (isinstance(n, (int, np.integer)) and n >= m):
            raise ScenarioError(f"num_robots must be an int >= {m} (one per subgroup), got {n!r}")
        if any(g.positions is not None for g in self.subgroups):
            raise ScenarioError(
                f"scenario {self.name!r} has explicit positions; num_robots cannot be changed"
            )
        counts = [n // m + (1 if k < n % m else 0) for k in range(m)]
        subs = tuple(
            Subgroup(g.behavior, g.site, c, g.radius, None, g.start)
            for g, c in zip(self.subgroups, counts, strict=True)
        )
        return Scenario(self.name, self.workspace, self.obstacles, subs, self.dt, self.params,
                        self.max_tries)

    # ------------------------------------------------------------------ start states
    def check_positions(self, x: np.ndarray, strict: bool = False,
                        robots: np.ndarray | None = None) -> str | None:
        """Why positions are not a valid start, or ``None`` if they are.

        ``x`` is (N, 2) for the whole team, or the rows of robot indices ``robots`` (then only
        the geometric checks run, not connectivity). ``strict`` uses the sampling margins
        (2 r_safe, 2 r_obs), otherwise the safety ones (r_safe, r_obs).
        """
        p = self.params
        k = 2.0 if strict else 1.0
        lo, hi = self.workspace[0] + p.r_wall, self.workspace[1] - p.r_wall
        ids = np.arange(len(x)) if robots is None else np.asarray(robots)
        groups = self.groups[ids]

        def who(r):
            return f"robot {ids[r]} (subgroup {groups[r]}) at {np.round(x[r], 4).tolist()}"

        out = np.flatnonzero(np.any((x < lo) | (x > hi), axis=1))
        if len(out):
            return f"{who(out[0])} is outside the workspace shrunk by r_wall={p.r_wall}"
        inside = np.flatnonzero(self.obstacles.contains(x))
        if len(inside):
            return f"{who(inside[0])} is inside an obstacle"
        d = self.obstacles.distance(x)
        close = np.flatnonzero(d < k * p.r_obs)
        if len(close):
            i = close[0]
            return f"{who(i)} is {d[i]:.4f} m from an obstacle (< {k * p.r_obs})"
        pairs = cKDTree(x).query_pairs(k * p.r_safe, output_type="ndarray")
        if len(pairs):
            i, j = sorted(int(v) for v in pairs[0])
            return (f"robots {ids[i]} and {ids[j]} are too close "
                    f"({np.linalg.norm(x[i] - x[j]):.4f} m < {k * p.r_safe})")
        if robots is not None:
            return None
        e = graph.los_edges(x, self.obstacles, p.r_comm)
        flags, _ = graph.subgroup_connectivity(groups, e)
        if not np.all(flags):
            g = int(np.flatnonzero(~flags)[0])
            return f"the LOS graph of subgroup {g} is disconnected (r_comm={p.r_comm})"
        if not graph.is_connected(len(x), e):
            return f"the global LOS graph is disconnected (r_comm={p.r_comm})"
        return None

    def sample_positions(self, rng: np.random.Generator) -> np.ndarray:
        """A valid start (N, 2): explicit positions where given, others drawn from ``rng``.

        Drawn robots are uniform in their subgroup's start box, rejected if closer than
        2 r_safe to a placed robot, 2 r_obs to an obstacle, or r_wall to the border; a full
        draw whose LOS graph is not connected globally and per subgroup is redrawn, up to
        ``max_tries`` times, then :class:`ScenarioError` says why the last draw failed.
        """
        fixed = all(g.positions is not None for g in self.subgroups)
        if fixed:
            x = np.concatenate([g.positions for g in self.subgroups])
            if self.jitter > 0:  # explicit positions perturbed by the seeded generator
                for _ in range(self.max_tries):
                    xj = x + rng.uniform(-self.jitter, self.jitter, x.shape)
                    if self.check_positions(xj, strict=False) is None:
                        return xj
            why = self.check_positions(x, strict=False)
            if why:
                raise ScenarioError(f"scenario {self.name!r}: invalid start: {why}")
            return x.copy()
        why = None
        for attempt in range(self.max_tries):
            x = self._draw(rng)
            if x is None:
                why = "could not place every robot collision-free in its start region"
                if attempt >= 9:  # the regions are too small or blocked: no point retrying
                    break
                continue
            why = self.check_positions(x, strict=False)
            if why is None:
                return x
        raise ScenarioError(
            f"scenario {self.name!r}: no valid start after {attempt + 1} draws; last: {why}"
        )

    def _draw(self, rng: np.random.Generator) -> np.ndarray | None:
        p = self.params
        placed = [g.positions for g in self.subgroups if g.positions is not None]
        acc = np.concatenate(placed) if placed else np.zeros((0, 2))
        out = []
        for g in self.subgroups:  # loop over subgroups; robots are drawn in vectorised batches
            if g.positions is not None:
                out.append(g.positions)
                continue
            region = g.start if g.start is not None else self.workspace
            lo = np.maximum(region[0], self.workspace[0] + p.r_wall)
            hi = np.minimum(region[1], self.workspace[1] - p.r_wall)
            got = np.zeros((0, 2))
            for _ in range(20):
                need = g.count - len(got)
                if need == 0:
                    break
                cand = rng.uniform(lo, hi, size=(4 * need + 8, 2))
                cand = cand[self.obstacles.distance(cand) >= 2 * p.r_obs]
                for c in cand:  # greedy acceptance; a few hundred candidates at most
                    pool = np.concatenate([acc, got])
                    if len(pool) == 0 or np.min(np.linalg.norm(pool - c, axis=1)) >= 2 * p.r_safe:
                        got = np.concatenate([got, c[None]])
                        if len(got) == g.count:
                            break
            if len(got) < g.count:
                return None
            acc = np.concatenate([acc, got])
            out.append(got)
        return np.concatenate(out)


# ---------------------------------------------------------------------- task targets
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
    for g, sub in enumerate(scenario.subgroups):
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


# ---------------------------------------------------------------------- built-ins
def paper_scenario(num_robots: int | None = None, **param_overrides) -> Scenario:
    """The paper's Fig. 1 set-up (module docstring table)."""
    params = ShieldParams.from_dict({"dt": 0.033}, **param_overrides)
    x0, x1 = -1.45, -0.75
    r = 0.25
    subs = (
        Subgroup(Behavior.RENDEZVOUS, (0.30, 0.00), 10, None, None, [[x0, 0.02], [x1, 0.42]]),
        Subgroup(Behavior.CIRCLE, (0.70, 0.60), 10, r, None, [[x0, 0.45], [x1, 0.85]]),
        Subgroup(Behavior.CIRCLE, (0.70, -0.60), 10, r, None, [[x0, -0.85], [x1, -0.45]]),
        Subgroup(Behavior.CIRCLE, (1.25, 0.00), 10, r, None, [[x0, -0.42], [x1, -0.02]]),
    )
    obstacles = Obstacles.from_polygons([
        box((-0.35, -1.0), (-0.05, -0.45)),
        box((-0.35, -0.2), (-0.05, 0.2)),
        box((-0.35, 0.45), (-0.05, 1.0)),
        box((0.6, -0.2), (0.9, 0.2)),
    ])
    sc = Scenario("paper", np.array([[-1.6, -1.0], [1.6, 1.0]]), obstacles, subs, params.dt,
                  params)
    return sc.with_num_robots(40 if num_robots is None else num_robots)


SCALE_SPACING = 0.3    # start grid spacing (m): 11.1 robots / m^2
SCALE_JITTER = 0.04    # uniform start jitter per coordinate (m), from reset(seed=...)
SCALE_BLOCK = 4        # one 0.12 m box obstacle per 4 x 4 grid cells (1.2 m x 1.2 m)


def scale_scenario(num_robots: int | None = None, **param_overrides) -> Scenario:
    """The ``scale`` family: N robots at constant robot and obstacle density.

    The workspace is a square of side ``ceil(sqrt(N)) * 0.3 m``, robots start on a 0.3 m grid
    (jittered by +-0.04 m from the seeded generator) so the start is LOS connected, one
    0.12 m box sits in the middle of every 4 x 4 block of grid cells (between four robots,
    off every grid edge), and M = 4 subgroups are the four vertical strips of the grid:
    strip 0 does biased rendezvous to its strip's centre, strips 1-3 circle formation around
    theirs (radius a quarter of the strip width). Cost per robot is comparable across N
    (``benchmarks/bench_scale.py``). Default N = 256.
    """
    n = 256 if num_robots is None else num_robots
    if not (isinstance(n, (int, np.integer)) and n >= 4):
        raise ScenarioError(f"num_robots must be an int >= 4 for 'scale', got {n!r}")
    params = ShieldParams.from_dict({"dt": 0.033}, **param_overrides)
    side_n = int(math.ceil(math.sqrt(n)))
    h = SCALE_SPACING
    width = side_n * h
    cols = np.arange(n) // side_n  # fill column by column
    rows = np.arange(n) % side_n
    x = np.stack([(cols + 0.5) * h, (rows + 0.5) * h], axis=1)
    strip = np.minimum(cols * 4 // side_n, 3)
    # one box per 4 x 4 cells, centred on a grid-cell corner between four robots
    centres = [((i + 2) * h, (j + 2) * h) for i in range(0, side_n - 3, 4)
               for j in range(0, side_n - 3, 4)]
    boxes = [box((cx - 0.06, cy - 0.06), (cx + 0.06, cy + 0.06)) for cx, cy in centres]
    subs = []
    for g in range(4):
        members = x[strip == g]
        if len(members) == 0:
            raise ScenarioError(f"num_robots={n} is too small to fill 4 strips")
        lo, hi = members.min(0), members.max(0)
        site = 0.5 * (lo + hi)
        beh = Behavior.RENDEZVOUS if g == 0 else Behavior.CIRCLE
        radius = None if g == 0 else max(0.25 * (hi[0] - lo[0] + h), 0.2)
        subs.append(Subgroup(beh, site, len(members), radius, members))
    return Scenario("scale", np.array([[0.0, 0.0], [width, side_n * h]]),
                    Obstacles.from_polygons(boxes), tuple(subs), params.dt, params,
                    jitter=SCALE_JITTER)


def list_scenarios() -> tuple[str, ...]:
    """Names of the built-in scenarios."""
    return BUILTIN


_TOP_KEYS = {"name", "workspace", "dt", "params", "obstacles", "subgroups"}
_OBSTACLE_KEYS = {"vertices"}
_SUBGROUP_KEYS = {"behavior", "site", "radius", "count", "positions", "start"}


def _check_keys(table: Any, allowed: set, where: str) -> None:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where} must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ScenarioError(
            f"unknown key {where + '.' if where != 'scenario' else ''}{unknown[0]!r} in "
            f"{where}; allowed: {sorted(allowed)}"
        )


def scenario_from_dict(data: Mapping, source: str = "<dict>", **param_overrides) -> Scenario:
    """Build a :class:`Scenario` from the TOML table layout (DESIGN.md section 5)."""
    _check_keys(data, _TOP_KEYS, "scenario")
    for key in ("workspace", "subgroups"):
        if key not in data:
            raise ScenarioError(f"{source}: missing required key {key!r}")
    name = str(data.get("name", Path(source).stem))
    workspace = _box_arg(data["workspace"], "workspace")
    try:
        params = ShieldParams.from_dict(dict(data.get("params", {})), **param_overrides)
    except ConfigError as exc:
        raise ScenarioError(f"{source}: [params]: {exc}") from None
    if "dt" in data:
        dt = float(data["dt"])
        if "dt" in data.get("params", {}) and abs(params.dt - dt) > 1e-12:
            raise ScenarioError(f"{source}: dt = {dt} disagrees with params.dt = {params.dt}")
    else:
        dt = params.dt
    obstacles_tbl = data.get("obstacles", [])
    if not isinstance(obstacles_tbl, list):
        raise ScenarioError(f"{source}: obstacles must be an array of tables ([[obstacles]])")
    polys = []
    for k, ob in enumerate(obstacles_tbl):
        _check_keys(ob, _OBSTACLE_KEYS, f"obstacles[{k}]")
        if "vertices" not in ob:
            raise ScenarioError(f"{source}: obstacles[{k}] is missing key 'vertices'")
        polys.append(_array(ob["vertices"], f"obstacles[{k}].vertices", (None, 2)))
    obstacles = Obstacles.from_polygons(polys)
    subs_tbl = data["subgroups"]
    if not isinstance(subs_tbl, list) or not subs_tbl:
        raise ScenarioError(f"{source}: subgroups must be a non-empty array of tables")
    subs = []
    for k, sg in enumerate(subs_tbl):
        where = f"subgroups[{k}]"
        _check_keys(sg, _SUBGROUP_KEYS, where)
        for key in ("behavior", "site"):
            if key not in sg:
                raise ScenarioError(f"{source}: {where} is missing key {key!r}")
        try:
            behavior = Behavior(sg["behavior"])
        except ValueError:
            raise ScenarioError(
                f"{source}: {where}.behavior: unknown behavior {sg['behavior']!r}; expected one "
                f"of {[b.value for b in Behavior]}"
            ) from None
        site = _array(sg["site"], f"{where}.site", (2,))
        pos = None
        if "positions" in sg:
            pos = _array(sg["positions"], f"{where}.positions", (None, 2))
            if len(pos) == 0:
                raise ScenarioError(f"{source}: {where}.positions is empty")
        if pos is None and "count" not in sg:
            raise ScenarioError(f"{source}: {where} needs 'positions' or 'count'")
        count = sg.get("count", len(pos) if pos is not None else 0)
        if not isinstance(count, int) or count < 1:
            raise ScenarioError(f"{source}: {where}.count must be an int >= 1, got {count!r}")
        if pos is not None and count != len(pos):
            raise ScenarioError(
                f"{source}: {where}.count = {count} but {len(pos)} positions are given"
            )
        radius = sg.get("radius")
        if behavior is Behavior.CIRCLE and radius is None:
            raise ScenarioError(f"{source}: {where} (circle) is missing key 'radius'")
        if behavior is Behavior.RENDEZVOUS and radius is not None:
            raise ScenarioError(f"{source}: {where}.radius is only valid for behavior 'circle'")
        if radius is not None and not (isinstance(radius, (int, float)) and radius > 0):
            raise ScenarioError(f"{source}: {where}.radius must be a number > 0, got {radius!r}")
        start = _box_arg(sg["start"], f"{where}.start") if "start" in sg else None
        subs.append(Subgroup(behavior, site, count, radius, pos, start))
    params = params.replace(dt=dt)
    sc = Scenario(name, workspace, obstacles, tuple(subs), dt, params)
    given = [g.positions is not None for g in subs]
    if any(given):  # explicit positions are checked on load (connectivity too if all are)
        ids = np.flatnonzero(np.repeat(given, [g.count for g in subs]))
        x = np.concatenate([g.positions for g in subs if g.positions is not None])
        why = sc.check_positions(x, strict=False, robots=None if all(given) else ids)
        if why:
            raise ScenarioError(f"{source}: invalid start: {why}")
    return sc


def load_scenario(name_or_path: str | Path | Scenario, num_robots: int | None = None,
                  **param_overrides) -> Scenario:
    """A built-in scenario by name or a TOML scenario file.

    :param name_or_path: ``"paper"``, a path to a ``.toml`` file, or a :class:`Scenario`.
    :param num_robots: override the robot count (split evenly over the subgroups); refused for
        scenarios with explicit positions.
    :param param_overrides: :class:`ShieldParams` fields to override (unknown -> error).
    """
    if isinstance(name_or_path, Scenario):
        sc = name_or_path
        if param_overrides:
            sc = dataclasses.replace(sc, params=sc.params.replace(**param_overrides))
        return sc if num_robots is None else sc.with_num_robots(num_robots)
    key = str(name_or_path)
    if key == "paper":
        return paper_scenario(num_robots, **param_overrides)
    if key == "scale":
        return scale_scenario(num_robots, **param_overrides)
    path = Path(key)
    if path.suffix != ".toml" and not path.exists():
        raise ScenarioError(
            f"unknown scenario {key!r}: not a built-in ({', '.join(BUILTIN)}) nor a TOML file"
        )
    if not path.is_file():
        raise ScenarioError(f"scenario file {str(path)!r} does not exist")
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario file {str(path)!r} is not valid TOML: {exc}") from None
    try:
        sc = scenario_from_dict(data, source=str(path), **param_overrides)
    except ScenarioError as exc:
        msg = str(exc)
        raise ScenarioError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    return sc if num_robots is None else sc.with_num_robots(num_robots)
