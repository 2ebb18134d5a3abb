"""Start states of a scenario: :func:`check_start` (why a start is invalid) and
:func:`sample_start` (a valid start drawn from a seeded generator).

Margins (the ``paper`` scenario's docstring lists them too):

- sampled robots keep pairwise >= 2 r_safe, exact obstacle distance >= 2 r_obs and border
  distance >= r_wall, and the draw is redone until the LOS graph (true r_comm, exact
  occlusion) is connected globally and within every subgroup;
- explicit positions need the safety margins only (r_safe, r_obs, r_wall) and the same
  connectivity;
- ``max_tries`` full draws (10 when robots cannot be placed at all), then
  :class:`~mlccst_env.errors.ScenarioError` says why the last draw failed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..errors import ScenarioError
from ..geometry import _kernels

#: a :class:`~.spec.Scenario` (typed loosely here: spec.py calls these functions)
Scenario = Any

__all__ = ["check_start", "sample_start"]


def check_start(sc: Scenario, x: np.ndarray, strict: bool = False,
                robots: np.ndarray | None = None) -> str | None:
    """Why positions are not a valid start of ``sc``, or ``None`` if they are.

    ``x`` is (N, 2) for the whole team, or the rows of robot indices ``robots`` (then only the
    geometric checks run, not connectivity). ``strict`` uses the sampling margins
    (2 r_safe, 2 r_obs), otherwise the safety ones (r_safe, r_obs).
    """
    lim = sc.limits
    k = 2.0 if strict else 1.0
    ids = np.arange(len(x)) if robots is None else np.asarray(robots)
    groups = sc.groups[ids]
    who = _namer(x, ids, groups)
    why = _box_why(sc, x, who)
    if why:
        return why
    inside = np.flatnonzero(sc.obstacles.contains(x))
    if len(inside):
        return f"{who(inside[0])} is inside an obstacle"
    d = sc.obstacles.distance(x, cap=k * lim.r_obs)  # exact below the cap
    close = np.flatnonzero(d < k * lim.r_obs)
    if len(close):
        i = close[0]
        return f"{who(i)} is {d[i]:.4f} m from an obstacle (< {k * lim.r_obs})"
    pairs = cKDTree(x).query_pairs(k * lim.r_safe, output_type="ndarray")
    if len(pairs):
        i, j = sorted(int(v) for v in pairs[0])
        return (f"robots {ids[i]} and {ids[j]} are too close "
                f"({np.linalg.norm(x[i] - x[j]):.4f} m < {k * lim.r_safe})")
    if robots is not None:
        return None
    return _connected_why(sc, x, groups)


def _namer(x: np.ndarray, ids: np.ndarray, groups: np.ndarray):
    """``who(r)``: how :func:`check_start`'s messages name row r of ``x``."""
    def who(r):
        return f"robot {ids[r]} (subgroup {groups[r]}) at {np.round(x[r], 4).tolist()}"

    return who


def _box_why(sc: Scenario, x: np.ndarray, who) -> str | None:
    """The first test of :func:`check_start`: a robot outside the shrunk workspace."""
    lo, hi = sc.inner_workspace
    out = np.flatnonzero(np.any((x < lo) | (x > hi), axis=1))
    if len(out):
        return f"{who(out[0])} is outside the workspace shrunk by r_wall={sc.limits.r_wall}"
    return None


def _drawn_why(sc: Scenario, x: np.ndarray) -> str | None:
    """:func:`check_start` (not strict) of a full draw of :func:`_draw` with no explicit
    positions and r_safe, r_obs > 0: the draw keeps robots 2 r_safe apart, 2 r_obs from the
    obstacles (so outside them) and inside the shrunk workspace up to round-off at its upper
    edge, so of its tests only the box and the graph can fail; the same answer."""
    groups = sc.groups
    return (_box_why(sc, x, _namer(x, np.arange(len(x)), groups))
            or _connected_why(sc, x, groups))


def _connected_why(sc: Scenario, x: np.ndarray, groups: np.ndarray) -> str | None:
    """The last test of :func:`check_start`: why the LOS graph of ``x`` is not connected
    globally and per subgroup, or None."""
    lim = sc.limits
    _, connected, _, flags, _, _, _ = _kernels().team_figures(
        np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(groups, dtype=np.int64),
        sc.num_subgroups, sc.obstacles.kernel_arrays(), float(lim.r_comm), False)
    if not np.all(flags):
        g = int(np.flatnonzero(~flags)[0])
        return f"the LOS graph of subgroup {g} is disconnected (r_comm={lim.r_comm})"
    if not connected:
        return f"the global LOS graph is disconnected (r_comm={lim.r_comm})"
    return None


def sample_start(sc: Scenario, rng: np.random.Generator) -> np.ndarray:
    """A valid start (N, 2): explicit positions where given, others drawn from ``rng``.

    Drawn robots are uniform in their subgroup's start box, rejected if closer than
    2 r_safe to a placed robot, 2 r_obs to an obstacle, or r_wall to the border; a full
    draw whose LOS graph is not connected globally and per subgroup is redrawn, up to
    ``max_tries`` times, then :class:`ScenarioError` says why the last draw failed.
    """
    fixed = all(g.positions is not None for g in sc.subgroups)
    if fixed:
        x = np.concatenate([g.positions for g in sc.subgroups])
        if sc.jitter > 0:  # explicit positions perturbed by the seeded generator
            for _ in range(sc.max_tries):
                xj = x + rng.uniform(-sc.jitter, sc.jitter, x.shape)
                if check_start(sc, xj, strict=False) is None:
                    return xj
        why = check_start(sc, x, strict=False)
        if why:
            raise ScenarioError(f"scenario {sc.name!r}: invalid start: {why}")
        return x.copy()
    why = None
    attempt = 0
    lim = sc.limits
    drawn_only = (all(g.positions is None for g in sc.subgroups) and lim.r_safe > 0
                  and lim.r_obs > 0)  # _drawn_why's conditions
    for attempt in range(sc.max_tries):
        drawn = _draw(sc, rng)
        if drawn is None:
            why = "could not place every robot collision-free in its start region"
            if attempt >= 9:  # the regions are too small or blocked: no point retrying
                break
            continue
        why = _drawn_why(sc, drawn) if drawn_only else check_start(sc, drawn, strict=False)
        if why is None:
            return drawn
    raise ScenarioError(
        f"scenario {sc.name!r}: no valid start after {attempt + 1} draws; last: {why}"
    )


def _draw(sc: Scenario, rng: np.random.Generator) -> np.ndarray | None:
    lim = sc.limits
    placed = [g.positions for g in sc.subgroups if g.positions is not None]
    acc = np.concatenate(placed) if placed else np.zeros((0, 2))
    out = []
    ws_lo, ws_hi = sc.inner_workspace
    for g in sc.subgroups:  # loop over subgroups; robots are drawn in vectorised batches
        if g.positions is not None:
            out.append(g.positions)
            continue
        region = g.start if g.start is not None else sc.workspace
        lo = np.maximum(region[0], ws_lo)
        hi = np.minimum(region[1], ws_hi)
        got = np.zeros((0, 2))
        for _ in range(20):
            need = g.count - len(got)
            if need == 0:
                break
            cand = rng.uniform(lo, hi, size=(4 * need + 8, 2))
            cand = cand[sc.obstacles.distance(cand, cap=2 * lim.r_obs) >= 2 * lim.r_obs]
            # greedy acceptance in draw order (one compiled pass over the candidates)
            keep = _kernels().greedy_accept(cand, np.concatenate([acc, got]), need,
                                            2 * lim.r_safe)
            got = np.concatenate([got, cand[keep]])
        if len(got) < g.count:
            return None
        acc = np.concatenate([acc, got])
        out.append(got)
    return np.concatenate(out)
