"""The map generator's pipeline (:func:`draw`): obstacles, free space, task regions, start
area, starts and the task configuration of one seed, each step redrawn from the same
generator when its check fails (the order, the checks and the knobs are the table of
:mod:`.generate`; the knobs come validated from :class:`~.knobs.MapGenerator`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..errors import ScenarioError
from ..geometry import Obstacles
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
from .shapes import door_wall, draw_shape
from .spec import Scenario, Subgroup

#: the validated knobs of a draw: a :class:`~.knobs.MapGenerator` (typed loosely here, so the
#: drawing does not import the knobs module that calls it)
MapGenerator = Any

__all__ = ["GRID_CELL", "REASONS", "GeneratedMap", "draw"]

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
#: 48 points on the unit circle (a circle region's curve is checked at them)
_RING = np.stack([np.cos(np.linspace(0, 2 * np.pi, 48, endpoint=False)),
                  np.sin(np.linspace(0, 2 * np.pi, 48, endpoint=False))], axis=1)


@dataclass(frozen=True)
class GeneratedMap:
    """One generated map and how it was found: ``scenario``, ``seed``, ``draws`` (obstacle
    layouts drawn, the last one kept), ``redraws`` (reason -> failed draws, every key of
    :data:`REASONS`) and ``obstacles``, how many obstacles it has as the ``obstacles`` knob
    counts them: a door wall is one obstacle, whatever number of boxes (2 or 3, the
    polygons of ``scenario.obstacles``) it is made of."""

    scenario: Scenario
    seed: int
    draws: int
    redraws: dict
    obstacles: int


def draw(gen: MapGenerator, seed: int) -> GeneratedMap:
    """The map of ``seed`` (an integer >= 0, validated by the caller) under the knobs of
    ``gen``, with its redraw counts; :class:`ScenarioError` naming the failed checks after
    ``gen.max_draws`` obstacle layouts."""
    rng = np.random.default_rng(seed)
    redraws = dict.fromkeys(REASONS, 0)
    for k in range(gen.max_draws):
        got = _layout(gen, rng, seed, redraws)
        if got is not None:
            return GeneratedMap(got[0], seed, k + 1, redraws, got[1])
    worst = ", ".join(f"{r}: {c}" for r, c in redraws.items() if c)
    raise ScenarioError(
        f"generate(seed={seed}): no valid map in {gen.max_draws} obstacle layouts "
        f"(failed checks: {worst}); leave more room: fewer or smaller obstacles, a larger "
        f"size, fewer robots")


def _layout(gen: MapGenerator, rng: np.random.Generator, seed: int, redraws: dict
            ) -> tuple[Scenario, int] | None:
    """One obstacle layout and up to ``_TASK_TRIES`` task / start draws on it: the map and
    its obstacle count, or None."""
    placed = _obstacles(gen, rng)
    if placed is None:
        redraws["obstacle_placement"] += 1
        return None
    obstacles, count = placed
    fs = free_space(obstacles, gen.workspace, gen.limits.r_wall, float(gen.clearance),
                    GRID_CELL)
    if fs.components != 1:
        redraws["free_space"] += 1
        return None
    for _ in range(_TASK_TRIES):
        sc, why = _task(gen, rng, seed, obstacles)
        if sc is not None:
            return sc, count
        redraws[why] += 1
    return None


def _obstacles(gen: MapGenerator, rng: np.random.Generator) -> tuple[Obstacles, int] | None:
    """The obstacles of one layout and how many were placed (a door wall one), or None."""
    lo, hi = gen.obstacles
    count = int(rng.integers(lo, hi + 1))
    ws = gen.workspace
    placed: list[Obstacles] = []  # each polygon on its own (validated once)
    walls = placed_count = 0
    for _ in range(count):
        kind = gen.kinds[int(rng.integers(len(gen.kinds)))]
        if kind == "door" and walls:  # one door wall a map; another kind instead
            free = [k for k in gen.kinds if k != "door"]
            if not free:
                break
            kind = free[int(rng.integers(len(free)))]
        for _try in range(_PLACE_TRIES):
            pieces = _place(gen, kind, rng, ws)
            if pieces is not None and _fits(gen, pieces, placed):
                placed.extend(Obstacles.from_polygons([v]) for v in pieces)
                walls += kind == "door"
                placed_count += 1
                break
        else:
            return None
    return Obstacles.concatenate(placed), placed_count


def _place(gen: MapGenerator, kind: str, rng: np.random.Generator, ws: np.ndarray
           ) -> list[np.ndarray] | None:
    t = float(rng.uniform(*gen.thickness))
    if kind == "door":
        w, h = gen.size
        vertical = bool(rng.random() < w / (w + h))  # walls across the longer side
        return door_wall(rng, ws, t, gen.door_width, vertical)
    e = float(rng.uniform(*gen.obstacle_size))
    v = draw_shape(kind, rng, e, t, gen.gap)
    half = 0.5 * (v.max(axis=0) - v.min(axis=0))
    lo, hi = ws[0] + gen.gap + half, ws[1] - gen.gap - half
    if np.any(lo >= hi):
        return None
    return [v + rng.uniform(lo, hi)]


def _fits(gen: MapGenerator, pieces: list[np.ndarray], placed: list[Obstacles]) -> bool:
    """The new pieces keep ``gap`` from every placed polygon (exact polygon distance: the
    pieces' edges clear the placed polygon, and neither lies inside the other), looking
    only at the placed polygons whose bounding box comes within ``gap``."""
    p = np.concatenate(pieces)
    q = np.concatenate([np.roll(v, -1, axis=0) for v in pieces])
    lo, hi = p.min(axis=0) - gen.gap, p.max(axis=0) + gen.gap
    for poly in placed:
        plo, phi = poly.bounds()
        if np.any(plo[0] > hi) or np.any(phi[0] < lo):
            continue
        if poly.segment_clearance(p, q, cap=gen.gap).min() < gen.gap:
            return False
        if poly.contains(p[:1])[0] or any(_inside(poly.vertices[:1], v)[0]
                                           for v in pieces):
            return False
    return True


def _task(gen: MapGenerator, rng: np.random.Generator, seed: int, obstacles: Obstacles
          ) -> tuple[Scenario | None, str]:
    """Task regions, start area, starts and the task configuration on ``obstacles``:
    (scenario, "") or (None, reason)."""
    m, counts, lim = gen.num_subgroups, gen.counts, gen.limits
    if gen.behaviors == "random":
        kinds = list(Behavior)
        behaviors = tuple(kinds[int(i)] for i in rng.integers(len(kinds), size=m))
    else:
        behaviors = gen.behaviors
    regions = _regions(gen, rng, obstacles, behaviors, counts)
    if regions is None:
        return None, "sites"
    sites, radii, reach = regions
    boxes = _start_boxes(gen, rng, obstacles, sites, reach)
    if boxes is None:
        return None, "start_area"
    name = f"random:{seed}"
    ws = gen.workspace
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
        not obstacles.num_polygons
        or obstacles.distance(config, cap=2 * lim.r_obs).min() >= 2 * lim.r_obs)
    if not ok or len(cKDTree(config).query_pairs(lim.r_safe)):
        return None, "task_configuration"
    held = task_configuration(final, assign_targets(final, x, "holdable"))
    if task_configuration_score(final, held) != 1:  # pragma: no cover - the same layout
        return None, "not_holdable"
    return final, ""


def _regions(gen: MapGenerator, rng: np.random.Generator, obstacles: Obstacles, behaviors, counts
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Sites (M, 2), circle radii (M,) (0 for rendezvous) and region reach (M,)
    (:mod:`.generate`, step 3), or None."""
    lim = gen.limits
    m = gen.num_subgroups
    margin = 2 * lim.r_obs + _SITE_MARGIN
    lo, hi = gen.workspace[0] + lim.r_wall, gen.workspace[1] - lim.r_wall
    radii, reach = np.zeros(m), np.zeros(m)
    for k, b in enumerate(behaviors):
        n = counts[k]
        if b is Behavior.CIRCLE:
            # neighbouring even slots 3 r_safe apart at least, and at most 0.9 of a
            # holdable link (so the circle's own layout can be held)
            chord = 2 * math.sin(math.pi / n) if n >= 2 else 1.0
            r_min = 1.5 * lim.r_safe / chord * 2 if n >= 2 else 0.0
            r_max = 0.9 * (1 - SLOT_SLACK) * lim.r_comm / chord
            r_lo, r_hi = gen.radius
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
        pick = _first_clear(obstacles, cand, idx, radii[k], room, margin)
        if pick is None:
            return None
        sites[k] = pick
    return sites, radii, reach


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


def _start_boxes(gen: MapGenerator, rng: np.random.Generator, obstacles: Obstacles,
                 sites: np.ndarray, reach: np.ndarray) -> np.ndarray | None:
    """Start boxes (M, 2, 2) of the start area (:mod:`.generate`, step 4), or None."""
    lim = gen.limits
    cols, rows, s = gen._block_shape()
    if rng.random() < 0.5:
        cols, rows = rows, cols
    size = np.array([cols * s, rows * s])
    margin = 2 * lim.r_obs + 0.01
    lo = gen.workspace[0] + lim.r_wall + margin
    hi = gen.workspace[1] - lim.r_wall - margin - size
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
    cells = rng.permutation(cols * rows)[: gen.num_subgroups]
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
