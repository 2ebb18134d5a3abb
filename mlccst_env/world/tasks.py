"""Per-robot task targets of a scenario's subgroups: :func:`assign_targets`.

Biased rendezvous robots target their subgroup's site; circle-formation robots get fixed slots
on their circle, assigned once per episode from the start positions.

Two slot layouts (``layout=``):

- ``"even"`` (``los_coordination_v1``): the n slots of a circle spread evenly,
  ``site + r (cos phi_k, sin phi_k)`` with ``phi_k = phi_0 + 2 pi k / n``; robots sorted by
  their angle around the site get slots in that order, with ``phi_0`` the circular mean of
  ``angle_(k) - 2 pi k / n`` (the rotation closest to the robots' angles). This layout need
  not be one the team can hold: at N = 8 on ``paper`` each two-robot circle has antipodal
  slots exactly r_comm apart, and the configuration with every robot on its slot is LOS
  disconnected on every start seed.
- ``"holdable"`` (default, ``los_coordination_v2``): the even layout when the task
  configuration (every circle robot on its slot, every rendezvous subgroup packed around its
  site) is LOS connected globally and within every subgroup with each link at most
  ``(1 - SLOT_SLACK) r_comm`` long, and every slot is valid (below); otherwise the nearest
  holdable layout found by a search over, per circle subgroup, its rotation (5 degree steps)
  and its spread (the even spacing, then arcs whose neighbouring slots are 0.9, 0.7, 0.5 of
  that range apart, then arcs of 0.75, 0.5, 0.35 of the even spacing), least change first:
  coordinate descent on the number of components, then (for teams small enough that it
  stays under half a second) a joint search over pairs of subgroups; large teams search the
  first candidates only (a work budget per pass, so a reset at N = 1024 stays well under a
  second). When the task regions are too far apart for any layout (their closest points,
  obstacles ignored, leave the subgroup graph disconnected), the even layout is kept without
  a search. In the task configuration a rendezvous subgroup is packed around its site (a
  triangular lattice ``CLUSTER_SPACING r_safe`` apart), as the shield lets it gather. Slots
  within ``2 r_obs`` of an obstacle or outside the shrunk workspace are never chosen. The
  slack leaves room for the range rows' discrete-time margin and for the spread of a
  rendezvous cluster around its site. The search is deterministic; the default check costs
  one compiled call (:func:`mlccst_env.kernels.configuration_scores`), the search a few
  milliseconds when it runs.
"""

from __future__ import annotations

import enum
import functools
import math
from typing import Any

import numpy as np

#: a :class:`~mlccst_env.scenarios.Scenario` (typed loosely here: the scenarios import this
#: module for :class:`Behavior` and their task checks)
Scenario = Any

__all__ = ["CLUSTER_SPACING", "SLOT_LAYOUTS", "SLOT_SLACK", "Behavior", "assign_targets",
           "task_configuration", "task_configuration_score"]

#: slot layouts of :func:`assign_targets`
SLOT_LAYOUTS = ("holdable", "even")
#: a holdable task configuration keeps every link it needs within (1 - SLOT_SLACK) r_comm
SLOT_SLACK = 0.05
#: a rendezvous subgroup is taken packed around its site at this many r_safe apart
CLUSTER_SPACING = 1.25
_TURN = math.radians(5.0)
_CHORDS = (0.9, 0.7, 0.5)  # arc spreads: neighbouring slots this fraction of the link range
_SHARES = (0.75, 0.5, 0.35)  # then arcs of this share of the even spacing (around obstacles)
_JOINT_BUDGET = 5_000_000  # candidate pairs x robots of the joint search (~0.5 s at most)
_PASS_BUDGET = 300_000  # candidates x robots per coordinate pass (~0.2 s; N = 1024: ~100)


class Behavior(str, enum.Enum):
    """Task of a subgroup."""

    RENDEZVOUS = "rendezvous"
    CIRCLE = "circle"


def _even(site: np.ndarray, radius: float, rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(order, slots (n, 2)): the even layout of robots at ``rel`` (n, 2) = x - site; robot
    ``order[k]`` gets ``slots[k]``."""
    n = len(rel)
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    order = np.argsort(ang, kind="stable")
    step = 2 * np.pi * np.arange(n) / n
    diff = ang[order] - step
    phi0 = math.atan2(np.sin(diff).sum(), np.cos(diff).sum())
    phi = phi0 + step
    return order, site + radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)


#: the rotations of a candidate set, in steps of ``_TURN``: 0, +1, -1, +2, ... (71 of them)
_ROTATIONS = np.array([0] + [s * k for k in range(1, 37) for s in (1, -1)][:-1])


def _candidates(site: np.ndarray, radius: float, n: int, phi0: float,
                r_link: float) -> np.ndarray:
    """Candidate slot sets (C, n, 2) of one circle, least change first: the even spread
    rotated by 0, +5, -5, +10, ... degrees (within one slot spacing), then each narrower arc
    (:data:`_CHORDS`, :data:`_SHARES`) centred at ``phi0`` rotated the same way around the
    whole circle."""
    rows, offsets = _pattern(n, float(radius), float(r_link))
    turns = phi0 + _ROTATIONS * _TURN  # (phi0 + k turn) + offset: the sets' order of operations
    phi = turns[rows][:, None] + offsets
    return site + radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1)


@functools.lru_cache(maxsize=64)
def _pattern(n: int, radius: float, r_link: float) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`_candidates` adds to the rotations ``phi0 + k turn``, which alone depend
    on phi0: the rotation of each candidate set (C,) and its slots' angle offsets (C, n)
    (the even spread's sets, then each narrower arc's); the same for every reset."""
    full = 2 * np.pi / n
    ks = _ROTATIONS
    keep = np.abs(ks) * _TURN <= full / 2 + 1e-12
    rows = [np.flatnonzero(keep)]
    offs = [np.broadcast_to(full * np.arange(n), (int(keep.sum()), n))]
    if n >= 2:
        steps = [2 * math.asin(c * r_link / (2 * radius)) for c in _CHORDS
                 if c * r_link < 2 * radius]
        steps = [s for s in steps if s < full] + [f * full for f in _SHARES]
        for step in steps:
            rows.append(np.arange(len(ks)))
            offs.append(np.broadcast_to((np.arange(n) - (n - 1) / 2) * step, (len(ks), n)))
    out = np.concatenate(rows), np.concatenate(offs)
    for a in out:
        a.setflags(write=False)
    return out


def _valid(scenario: Scenario, cands: np.ndarray) -> np.ndarray:
    """Bool (C,): every slot of the candidate inside the shrunk workspace and at least
    2 r_obs from every obstacle."""
    pts = cands.reshape(-1, 2)
    lo, hi = scenario.inner_workspace
    ok = np.all((pts >= lo) & (pts <= hi), axis=1)
    if scenario.obstacles.num_polygons:
        need = 2 * scenario.limits.r_obs  # capped there: only near edges are looked at
        ok &= scenario.obstacles.distance(pts, cap=need) >= need
    return ok.reshape(cands.shape[:2]).all(axis=1)


def _cluster(site: np.ndarray, n: int, spacing: float) -> np.ndarray:
    """The n points (n, 2) of a triangular lattice of the given spacing nearest to ``site``
    (ties by angle): how a rendezvous subgroup packs around its site under the shield."""
    k = int(math.ceil(math.sqrt(n))) + 2
    i, j = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
    pts = np.stack([i + 0.5 * j, (math.sqrt(3) / 2) * j], axis=-1).reshape(-1, 2) * spacing
    order = np.lexsort((np.arctan2(pts[:, 1], pts[:, 0]), np.round(np.hypot(*pts.T), 12)))
    return site + pts[order[:n]]


def task_configuration(scenario: Scenario, targets: np.ndarray) -> np.ndarray:
    """The configuration (N, 2) the targets ask for: every circle robot on its slot, every
    rendezvous subgroup packed around its site on a triangular lattice of spacing
    ``CLUSTER_SPACING r_safe`` (the densest the shield lets them gather, with a margin)."""
    config = np.array(targets, dtype=float)
    spacing = CLUSTER_SPACING * scenario.limits.r_safe
    for g, sub in enumerate(scenario.subgroups):
        if sub.behavior is Behavior.RENDEZVOUS:
            idx = np.flatnonzero(scenario.groups == g)
            config[idx] = _cluster(sub.site, len(idx), spacing)
    return config


def task_configuration_score(scenario: Scenario, config: np.ndarray,
                             r_link: float | None = None) -> int:
    """For a configuration ``config`` (N, 2) (e.g. :func:`task_configuration`), the
    components of its LOS graph plus the surplus components of every
    subgroup (:func:`mlccst_env.kernels.configuration_scores`): 1 when it is LOS connected
    globally and within every subgroup with links at most ``r_link`` (default
    ``(1 - SLOT_SLACK) r_comm``)."""
    from ..geometry import _kernels

    r = (1 - SLOT_SLACK) * scenario.limits.r_comm if r_link is None else float(r_link)
    x = np.ascontiguousarray(config, dtype=float)
    return int(_kernels().configuration_scores(
        x, np.zeros(0, dtype=np.int64), np.zeros((1, 0, 2)),
        np.ascontiguousarray(scenario.groups, dtype=np.int64), scenario.num_subgroups,
        scenario.obstacles.kernel_arrays(), r, 0)[0])


def assign_targets(scenario: Scenario, positions: np.ndarray,
                   layout: str = "holdable") -> np.ndarray:
    """Per-robot task target (N, 2): the site (rendezvous) or a fixed slot on the circle, in
    the slot ``layout`` of the module docstring (``"holdable"`` or ``"even"``)."""
    if layout not in SLOT_LAYOUTS:
        from ..errors import ConfigError

        raise ConfigError(f"slot layout must be one of {SLOT_LAYOUTS}, got {layout!r}")
    x = np.asarray(positions, dtype=float)
    groups = scenario.groups
    targets = np.zeros_like(x)
    circles: list[tuple[np.ndarray, np.ndarray, float]] = []  # (robots, rel, phi0)
    for g, sub in enumerate(scenario.subgroups):  # loop over subgroups
        idx = np.flatnonzero(groups == g)
        if sub.behavior is Behavior.RENDEZVOUS:
            targets[idx] = sub.site
            continue
        rel = x[idx] - sub.site
        order, slots = _even(sub.site, float(sub.radius or 0.0), rel)
        targets[idx[order]] = slots
        first = slots[0] - sub.site
        circles.append((idx, rel, math.atan2(first[1], first[0])))
    if layout == "even" or not circles:
        return targets
    return _holdable(scenario, targets, circles)


def _assign(site: np.ndarray, rel: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Slots (n, 2) reordered so robot k (offsets ``rel`` (n, 2) from the site) gets the
    slot of its rank by angle measured from the middle of the layout's largest gap."""
    n = len(rel)
    if n == 1:
        return slots
    s_ang = np.arctan2(slots[:, 1] - site[1], slots[:, 0] - site[0])
    order_s = np.argsort(np.mod(s_ang, 2 * np.pi))
    s_sorted = np.mod(s_ang[order_s], 2 * np.pi)
    gaps = np.diff(np.concatenate([s_sorted, s_sorted[:1] + 2 * np.pi]))
    k = int(np.argmax(gaps))
    cut = s_sorted[k] + gaps[k] / 2  # middle of the largest gap
    s_rank = np.argsort(np.mod(s_ang - cut, 2 * np.pi), kind="stable")
    r_ang = np.arctan2(rel[:, 1], rel[:, 0])
    r_rank = np.argsort(np.mod(r_ang - cut, 2 * np.pi), kind="stable")
    out = np.empty_like(slots)
    out[r_rank] = slots[s_rank]
    return out


def _regions_linkable(scenario: Scenario, config: np.ndarray, r_link: float) -> bool:
    """A necessary condition for any holdable layout: the subgroups, linked when the closest
    points of their task regions (a circle's curve; a rendezvous subgroup's packed disk,
    from ``config``) are within ``r_link`` (obstacles ignored), form a connected graph."""
    m = scenario.num_subgroups
    sites, radii, groups = scenario.sites, scenario.radii, scenario.groups
    reach = radii.copy()  # a circle's curve; a rendezvous disk reaches its cluster's radius
    for g in range(m):
        if radii[g] == 0:
            reach[g] = float(np.linalg.norm(config[groups == g] - sites[g], axis=1).max())
    d = np.linalg.norm(sites[:, None] - sites[None], axis=2)
    gap = np.maximum(d - reach[:, None] - reach[None], 0.0)
    inner = np.abs(radii[:, None] - radii[None]) - d  # one circle inside the other
    gap = np.maximum(gap, np.where((radii[:, None] > 0) & (radii[None] > 0), inner, 0.0))
    linked = gap <= r_link
    seen, todo = {0}, [0]
    while todo:
        g = todo.pop()
        for h in np.flatnonzero(linked[g]).tolist():
            if h not in seen:
                seen.add(h)
                todo.append(h)
    return len(seen) == m


def _holdable(scenario: Scenario, targets: np.ndarray, circles: list) -> np.ndarray:
    """The holdable layout search of the module docstring, from the even ``targets``."""
    from ..geometry import _kernels

    k = _kernels()
    r_link = (1 - SLOT_SLACK) * scenario.limits.r_comm
    groups = np.ascontiguousarray(scenario.groups, dtype=np.int64)
    m, obs = scenario.num_subgroups, scenario.obstacles.kernel_arrays()
    config = np.ascontiguousarray(task_configuration(scenario, targets))

    def scores(rows: np.ndarray, cands: np.ndarray, base: np.ndarray) -> np.ndarray:
        # stop at the first holdable candidate (score 1, the least): argmin is unchanged
        return k.configuration_scores(base, rows, cands, groups, m, obs, r_link, 1)

    none = np.zeros(0, dtype=np.int64)
    best = int(scores(none, np.zeros((1, 0, 2)), config)[0])
    even_ok = [bool(_valid(scenario, config[idx][None])[0]) for idx, _, _ in circles]
    if best == 1 and all(even_ok):
        return targets
    if all(even_ok) and not _regions_linkable(scenario, config, r_link):
        return targets  # no layout can link the subgroups: nothing to search for
    options = []
    for idx, _rel, phi0 in circles:
        g = int(groups[idx[0]])
        sub = scenario.subgroups[g]
        cands = _candidates(sub.site, float(sub.radius or 0.0), len(idx), phi0, r_link)
        ok = _valid(scenario, cands)
        cands = cands[ok] if ok.any() else cands[:1]
        # least change first, within the work budget of a pass (large teams search less)
        cands = cands[:max(1, _PASS_BUDGET // (len(config) * len(circles)))]
        options.append((np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(cands)))
    # 0: the even layout itself (candidate 0); -1: an even layout with an invalid slot, which
    # the first pass replaces whatever the score
    choice = [0 if ok else -1 for ok in even_ok]
    for _ in range(3):  # coordinate descent: one subgroup at a time, least change first
        changed = False
        for c, (rows, cands) in enumerate(options):
            s = scores(rows, cands, config)
            pick = int(np.argmin(s))
            if choice[c] < 0 or s[pick] < best or (s[pick] == best and pick < choice[c]):
                changed = changed or pick != choice[c]
                choice[c], best = pick, int(s[pick])
                config[rows] = cands[pick]
            if best == 1 and min(choice) >= 0:
                break
        if (best == 1 and min(choice) >= 0) or not changed:
            break
    # two subgroups must move together: a joint search over pairs, within a work budget (it
    # is quadratic in the candidates; large teams whose even layout is not holdable keep the
    # coordinate descent's best)
    budget = max((len(a[1]) * len(b[1]) for i, a in enumerate(options)
                  for b in options[i + 1:]), default=0) * len(config)
    if best > 1 and budget <= _JOINT_BUDGET:
        for a in range(len(options)):
            for b in range(a + 1, len(options)):
                rows_a, cands_a = options[a]
                rows_b, cands_b = options[b]
                trial = config.copy()
                for i in range(len(cands_a)):
                    trial[rows_a] = cands_a[i]
                    s = scores(rows_b, cands_b, trial)
                    j = int(np.argmin(s))
                    if s[j] < best:
                        best = int(s[j])
                        config[rows_a], config[rows_b] = cands_a[i], cands_b[j]
                        if best == 1:
                            break
                if best == 1:
                    break
            if best == 1:
                break
    out = targets.copy()
    for idx, rel, _phi0 in circles:
        g = int(groups[idx[0]])
        out[idx] = _assign(scenario.subgroups[g].site, rel, config[idx])
    return out
