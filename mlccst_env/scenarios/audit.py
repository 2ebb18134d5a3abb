"""An independent audit of a map: :func:`audit_map` lists what is wrong with a scenario whose
subgroups all have explicit start positions (a generated map, a hand-written one).

It shares no code with the generator (:mod:`.generate`) nor with the compiled kernels: plain
numpy geometry (point-segment distances, segment intersections, crossing numbers) and scipy
graph components. Checked:

- obstacles pairwise disjoint and at least ``gap`` apart (edge-edge distance, and neither
  inside the other);
- the free space (the workspace shrunk by r_wall, at exact distance >= ``clearance`` from
  every obstacle) in one piece, on a grid of ``cell`` (1 cm by default, finer than the
  generator's 2 cm);
- starts inside the shrunk workspace, at least 2 r_obs from every obstacle and 2 r_safe from
  each other (the start sampler's margins), LOS connected (range r_comm, exact occlusion)
  globally and within every subgroup;
- every site in the shrunk workspace and at least 2 r_obs from the obstacles, and a circle's
  whole curve too (sampled every 2 degrees);
- the task configuration the env sends the team to (``assign_targets(..., "holdable")`` and
  ``task_configuration``) LOS connected globally and per subgroup with links at most
  (1 - SLOT_SLACK) r_comm, every point of it at least 2 r_obs from the obstacles.

It costs ~0.1 s for the default 3.2 x 2 m workspace (the grid dominates): a test and
benchmark tool, not a per-reset check.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from ..geometry import point_segment_distance, segment_segment_distance, segments_intersect
from ..world.tasks import SLOT_SLACK, assign_targets, task_configuration
from .spec import Scenario

__all__ = ["audit_map"]


def _edges(polys: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return (np.concatenate(polys), np.concatenate([np.roll(p, -1, axis=0) for p in polys]))


def _inside(x: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Bool (n,): crossing number of each point against one polygon."""
    a, b = poly, np.roll(poly, -1, axis=0)
    y = x[:, 1:2]
    cross = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = a[None, :, 0] + (y - a[None, :, 1]) / (b[None, :, 1] - a[None, :, 1]) * (
            b[None, :, 0] - a[None, :, 0])
    return (np.count_nonzero(cross & (x[:, :1] < xc), axis=1) % 2) == 1


def _distance(x: np.ndarray, polys: list[np.ndarray]) -> np.ndarray:
    """Exact distance (n,) to the union of the polygons (0 inside; inf without any)."""
    if not polys:
        return np.full(len(x), np.inf)
    a, b = _edges(polys)
    d = np.empty(len(x))
    for s in range(0, len(x), 4096):  # (4096, E) at a time
        d[s:s + 4096] = point_segment_distance(x[s:s + 4096, None], a[None], b[None]).min(1)
    for p in polys:
        d[_inside(x, p)] = 0.0
    return d


def _los_connected(x: np.ndarray, groups: np.ndarray, polys: list[np.ndarray],
                   r: float) -> tuple[bool, list[bool]]:
    """(global, per subgroup): the LOS graph with links <= r connected."""
    i, j = np.triu_indices(len(x), k=1)
    near = np.linalg.norm(x[i] - x[j], axis=1) <= r
    i, j = i[near], j[near]
    if polys and len(i):
        a, b = _edges(polys)
        hit = segments_intersect(x[i][:, None], x[j][:, None], a[None], b[None]).any(axis=1)
        for p in polys:
            hit |= _inside(x[i], p)
        i, j = i[~hit], j[~hit]
    adj = np.zeros((len(x), len(x)), dtype=bool)
    adj[i, j] = adj[j, i] = True
    whole = connected_components(adj, directed=False)[0] == 1
    per = [connected_components(adj[np.ix_(groups == g, groups == g)], directed=False)[0] == 1
           for g in np.unique(groups)]
    return bool(whole), per


def audit_map(sc: Scenario, gap: float = 0.0, clearance: float | None = None,
              cell: float = 0.01) -> list[str]:
    """What is wrong with ``sc`` (module docstring), ``[]`` when nothing is.

    :param gap: least distance between two obstacles (0: only disjoint).
    :param clearance: free-space clearance (m); default r_obs.
    :param cell: free-space grid cell (m); a map whose free space is connected at
        ``clearance + c`` passes on a grid finer than ``c / 1.2``.
    """
    if any(g.positions is None for g in sc.subgroups):
        return ["a subgroup has no explicit start positions (only maps with starts audit)"]
    lim = sc.limits
    polys = sc.obstacles.polygons()
    problems: list[str] = []
    for k, p in enumerate(polys):
        for m, q in enumerate(polys[k + 1:], start=k + 1):
            a, b = _edges([p])
            e, f = _edges([q])
            dist = segment_segment_distance(a[:, None], b[:, None], e[None], f[None]).min()
            if dist < max(gap, 1e-12) - 1e-9 or _inside(q[:1], p)[0] or _inside(p[:1], q)[0]:
                problems.append(f"obstacles {k} and {m} are {dist:.4f} m apart (< {gap})")
    lo, hi = sc.inner_workspace
    c = lim.r_obs if clearance is None else clearance
    gx, gy = np.arange(lo[0], hi[0], cell), np.arange(lo[1], hi[1], cell)
    pts = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
    free = (_distance(pts, polys) >= c + cell / 2).reshape(len(gy), len(gx))
    count = ndimage.label(free)[1]
    if count != 1:
        problems.append(f"the free space at clearance {c} m is in {count} pieces")
    x = np.concatenate([g.positions for g in sc.subgroups])
    groups = sc.groups
    if np.any((x < lo) | (x > hi)):
        problems.append("a start is outside the workspace shrunk by r_wall")
    if _distance(x, polys).min() < 2 * lim.r_obs - 1e-12:
        problems.append(f"a start is closer than 2 r_obs = {2 * lim.r_obs} m to an obstacle")
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    np.fill_diagonal(d, np.inf)
    if d.min() < 2 * lim.r_safe - 1e-12:
        problems.append(f"two starts are closer than 2 r_safe = {2 * lim.r_safe} m")
    whole, per = _los_connected(x, groups, polys, lim.r_comm)
    if not whole:
        problems.append("the starts' LOS graph is disconnected")
    problems += [f"the starts' LOS graph of subgroup {g} is disconnected"
                 for g, ok in enumerate(per) if not ok]
    t = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    for k, g in enumerate(sc.subgroups):
        pts = g.site[None] if not g.radius else np.concatenate(
            [g.site[None], g.site + g.radius * np.stack([np.cos(t), np.sin(t)], axis=1)])
        if np.any((pts < lo) | (pts > hi)) or _distance(pts, polys).min() < 2 * lim.r_obs:
            problems.append(f"subgroup {k}'s task region is not in free space with margin "
                            f"2 r_obs")
    config = task_configuration(sc, assign_targets(sc, x, "holdable"))
    whole, per = _los_connected(config, groups, polys, (1 - SLOT_SLACK) * lim.r_comm)
    if not (whole and all(per)):
        problems.append("the task configuration is not holdable (LOS graph with links <= "
                        f"{1 - SLOT_SLACK} r_comm disconnected)")
    if _distance(config, polys).min() < 2 * lim.r_obs:
        problems.append("a point of the task configuration is closer than 2 r_obs to an "
                        "obstacle")
    return problems
