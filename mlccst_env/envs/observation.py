"""Fixed-size per-robot observations, built for the whole team at once (one compiled call).

Layout (``obs_dim = 6 + M + 5 K + 3 K_o + 4 H + 2 C + 5 K_s + 5 K_x + T + 2 R + 2 P + 2 S``;
the env's class docstring has the table):

=====================  =====  ===========================================================
slice                  size   content
=====================  =====  ===========================================================
``position``           2      own position (m, world frame)
``subgroup``           M      one-hot subgroup label
``target``             2      vector to the own task target (site, or circle slot) (m)
``waypoint``           2      vector to the next navigation waypoint (= target if in sight)
``neighbours``         5 K    K nearest robots, nearest first, each (dx, dy, valid,
                              same_subgroup, los); padded rows are all zero
``obstacle_points``    3 K_o  K_o nearest obstacle boundary samples, each (dx, dy, valid)
``held_edges``         4 H    the robot's H tightest edges of the tree the shield enforced
                              in the step just taken, each (dx, dy, margin, valid) with
                              ``margin = (r_comm - |dx, dy|) / (u_max dt)`` clipped to
                              [-10, 10]: full-speed steps to the range limit, smallest
                              first; padded rows all zero (H = 0 by default: no block)
``correction``         2 C    with ``correction=True`` (C = 1): the shield's change of this
                              robot's command in the step just taken, ``(u_i - u_hat_i) /
                              u_max`` (zero without a shield and at reset)
``own_neighbours``     5 K_s  the K_s nearest robots of the own subgroup, nearest first, each
                              (dx, dy, valid, same_subgroup = 1, los); padded rows all 0
``other_neighbours``   5 K_x  the K_x nearest robots of the other subgroups, likewise
                              (same_subgroup = 0)
``time_left``          T      with ``time_left=True`` (T = 1): the share of the episode still
                              to run, ``(max_cycles - step) / max_cycles`` in [0, 1]
``in_region``          2 R    with ``in_region=True`` (R = 1): 1 when this robot is within
                              :data:`~mlccst_env.world.success.SUCCESS_TOL` of its task region,
                              and the share of the team that is (1: team success)
``progress_clock``     2 P    with ``progress_clock=True`` (P = 1): the steps since the
                              team's mean task distance last fell by 5 mm, in units of
                              :data:`CLOCK_STEPS` steps clipped to :data:`CLOCK_CAP`, and 1
                              while the nominal controller is in an escape (``nominal=
                              "escape"``, :class:`~mlccst_env.agents.EscapePolicy`)
``scripted``           2 S    with ``scripted=True`` (S = 1): the nominal controller's
                              command of this robot in this state (``nominal="task"``: the
                              :class:`~mlccst_env.agents.TaskPolicy`, ``"escape"``: the
                              :class:`~mlccst_env.agents.EscapePolicy`), ``u / u_max``
                              (what a residual policy adds to); always the last block
=====================  =====  ===========================================================

The two subgroup blocks make an observation whose content does not depend on the team size:
with the K nearest robots alone, at N = 16 most of them are the own subgroup's and the other
subgroups (and the tree partners) fall out of view; with ``neighbours=0`` and both blocks
(e.g. 3 and 3) a policy sees its own subgroup and the rest of the team at every N.

Relative vectors are ``other - own``. The held edges tell a policy which of its links the
shield is keeping and how close each is to the range limit, i.e. where its command is about to
be corrected; the partner of a stretched link is often not among the K nearest robots. The
margin is in steps, not metres, because what matters is millimetres: with gamma = 10 the
range row lets an edge open at about gamma times its margin per second, so a full-speed
command is corrected within 2 cm (3 steps) of the limit, and in metres that would be an
input of 0.001-0.02 beside positions of order 1. They
come from ``env.enforced_edges`` (set by :class:`~mlccst_env.wrappers.MLCCSTShield`; none
without a shield and in the reset observation, where the block is all zero).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["CLOCK_CAP", "CLOCK_STEPS", "ENV_BLOCKS", "ObservationLayout", "build_observations",
           "held_edge_features", "subgroup_neighbour_features"]

#: the progress clock counts steps in units of this many steps ...
CLOCK_STEPS = 100
#: ... and is clipped here (300 steps without progress)
CLOCK_CAP = 3.0

_SIZES_AFTER_BASE = ("held_edges", "correction", "own_neighbours", "other_neighbours",
                     "time_left", "in_region", "progress_clock", "scripted")
#: the blocks the env fills from its own episode state (:func:`build_observations` ``blocks``)
ENV_BLOCKS = ("time_left", "in_region", "progress_clock")


@dataclass(frozen=True)
class ObservationLayout:
    """Slices of the per-robot observation vector for M subgroups, K robots, K_o points."""

    num_subgroups: int
    neighbours: int = 6
    obstacle_points: int = 4
    held_edges: int = 0
    correction: bool = False
    own_neighbours: int = 0
    other_neighbours: int = 0
    scripted: bool = False
    time_left: bool = False
    in_region: bool = False
    progress_clock: bool = False

    @property
    def base_dim(self) -> int:
        """Size without the optional blocks (what the compiled observation kernel fills)."""
        return 6 + self.num_subgroups + 5 * self.neighbours + 3 * self.obstacle_points

    @cached_property
    def extra(self) -> bool:
        """Whether any block beyond the kernel's is present."""
        return any(self._size(n) for n in _SIZES_AFTER_BASE)

    @cached_property
    def env_blocks(self) -> bool:
        """Whether any block the env fills from its episode state (:data:`ENV_BLOCKS`) is
        present."""
        return any(self._size(n) for n in ENV_BLOCKS)

    @property
    def dim(self) -> int:
        return self.base_dim + sum(self._size(n) for n in _SIZES_AFTER_BASE)

    def _size(self, name: str) -> int:
        return self._sizes[name]

    @cached_property
    def _sizes(self) -> dict[str, int]:
        """Every block's size (computed once: the env reads them at every step)."""
        return {"position": 2, "subgroup": self.num_subgroups, "target": 2, "waypoint": 2,
                "neighbours": 5 * self.neighbours,
                "obstacle_points": 3 * self.obstacle_points,
                "held_edges": 4 * self.held_edges, "correction": 2 * self.correction,
                "own_neighbours": 5 * self.own_neighbours,
                "other_neighbours": 5 * self.other_neighbours,
                "time_left": int(self.time_left), "in_region": 2 * self.in_region,
                "progress_clock": 2 * self.progress_clock,
                "scripted": 2 * self.scripted}

    def _start(self, name: str) -> int:
        m, k = self.num_subgroups, self.neighbours
        fixed = {"position": 0, "subgroup": 2, "target": 2 + m, "waypoint": 4 + m,
                 "neighbours": 6 + m, "obstacle_points": 6 + m + 5 * k}
        if name in fixed:
            return fixed[name]
        start = self.base_dim
        for block in _SIZES_AFTER_BASE:
            if block == name:
                return start
            start += self._size(block)
        raise KeyError(name)

    def slice(self, name: str) -> slice:
        s = self._start(name)
        return slice(s, s + self._size(name))

    def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Named views of observations (..., dim); neighbours (..., K, 5), points (..., K_o, 3)."""
        obs = np.asarray(obs)
        lead = obs.shape[:-1]
        out = {n: obs[..., self.slice(n)] for n in ("position", "subgroup", "target",
                                                    "waypoint")}
        out["neighbours"] = obs[..., self.slice("neighbours")].reshape(*lead, self.neighbours, 5)
        out["obstacle_points"] = obs[..., self.slice("obstacle_points")].reshape(
            *lead, self.obstacle_points, 3)
        out["held_edges"] = obs[..., self.slice("held_edges")].reshape(*lead, self.held_edges, 4)
        out["correction"] = obs[..., self.slice("correction")]
        for name, k in (("own_neighbours", self.own_neighbours),
                        ("other_neighbours", self.other_neighbours)):
            out[name] = obs[..., self.slice(name)].reshape(*lead, k, 5)
        for name in ENV_BLOCKS:
            out[name] = obs[..., self.slice(name)]
        out["scripted"] = obs[..., self.slice("scripted")]
        return out

    def bounds(self, workspace: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) (dim,) float32 bounds of the observation box."""
        ws = np.asarray(workspace, dtype=float)
        span = float(np.max(ws[1] - ws[0]))
        low = np.full(self.dim, -span)
        high = np.full(self.dim, span)
        low[self.slice("position")], high[self.slice("position")] = ws[0], ws[1]
        low[self.slice("subgroup")], high[self.slice("subgroup")] = 0.0, 1.0
        nb = np.arange(self.neighbours) * 5 + self._start("neighbours")
        for c in (2, 3, 4):
            low[nb + c], high[nb + c] = 0.0, 1.0
        op = np.arange(self.obstacle_points) * 3 + self._start("obstacle_points")
        low[op + 2], high[op + 2] = 0.0, 1.0
        he = np.arange(self.held_edges) * 4 + self._start("held_edges")
        low[he + 2], high[he + 2] = -10.0, 10.0  # margin in steps, clipped
        low[he + 3], high[he + 3] = 0.0, 1.0
        low[self.slice("correction")], high[self.slice("correction")] = -2.0, 2.0
        for name, k in (("own_neighbours", self.own_neighbours),
                        ("other_neighbours", self.other_neighbours)):
            rows = np.arange(k) * 5 + self._start(name)
            for c in (2, 3, 4):
                low[rows + c], high[rows + c] = 0.0, 1.0
        low[self.slice("time_left")], high[self.slice("time_left")] = 0.0, 1.0
        low[self.slice("in_region")], high[self.slice("in_region")] = 0.0, 1.0
        clock = self.slice("progress_clock")
        low[clock], high[clock] = 0.0, [CLOCK_CAP, 1.0][:clock.stop - clock.start]
        low[self.slice("scripted")], high[self.slice("scripted")] = -1.0, 1.0
        return low.astype(np.float32), high.astype(np.float32)


def build_observations(world, layout: ObservationLayout, edges: np.ndarray | None = None,
                       correction: np.ndarray | None = None,
                       scripted=None, blocks=None) -> np.ndarray:
    """Observations (N, dim) float32 of every robot of ``world`` (a :class:`World`), in one
    compiled call with the rest of the state's figures (:meth:`World.observe`,
    :func:`mlccst_env.kernels.observations`): k nearest robots and boundary samples by
    distance (ties by index), the LOS flag from the world's LOS edges; then, when the layout
    has them, the held-edge block of the tree ``edges`` (:func:`held_edge_features`), the
    shield's last ``correction`` (N, 2) m/s (``None``: zero), the subgroup neighbour blocks
    (:func:`subgroup_neighbour_features`), the env's episode blocks (:data:`ENV_BLOCKS`:
    ``blocks[name]`` (N, size), or a callable returning that dict, called once the world's
    figures of this state are cached) and the ``scripted`` command (N, 2) m/s (an array, or
    a callable returning it, likewise)."""
    obs = world.observe(layout.neighbours, layout.obstacle_points)
    if not layout.extra:
        return obs
    lim = world.limits
    n = len(obs)
    parts = [obs]
    if layout.held_edges:
        held = held_edge_features(world.positions, edges, layout.held_edges, lim.r_comm,
                                  lim.u_max * lim.dt)
        parts.append(held.reshape(n, -1))
    if layout.correction:
        parts.append(np.zeros((n, 2), dtype=np.float32) if correction is None
                     else (np.asarray(correction) / lim.u_max).astype(np.float32))
    if layout.own_neighbours or layout.other_neighbours:
        own, other = subgroup_neighbour_features(world.positions, world.groups,
                                                 world.los_edges(), layout.own_neighbours,
                                                 layout.other_neighbours)
        parts += [own.reshape(n, -1), other.reshape(n, -1)]
    if layout.env_blocks:
        given = blocks() if callable(blocks) else (blocks or {})
        for name in ENV_BLOCKS:
            if layout._size(name):
                parts.append(np.asarray(given[name], dtype=np.float32).reshape(n, -1))
    if layout.scripted:
        cmd = scripted() if callable(scripted) else scripted  # after observe(): cached figures
        parts.append(np.zeros((n, 2), dtype=np.float32) if cmd is None
                     else (np.asarray(cmd) / lim.u_max).astype(np.float32))
    return np.concatenate(parts, axis=1)


def subgroup_neighbour_features(x: np.ndarray, groups: np.ndarray, los_edges: np.ndarray,
                                k_own: int, k_other: int) -> tuple[np.ndarray, np.ndarray]:
    """The two subgroup blocks (N, k_own, 5) and (N, k_other, 5) float32 (module docstring)
    of positions ``x`` (N, 2), labels ``groups`` (N,) and the LOS graph ``los_edges`` (E, 2):
    for each robot its nearest robots of the own subgroup and of the others, nearest first
    (ties by index), as ``(dx, dy, 1, same_subgroup, los)``; missing rows all zero.
    Vectorised over the (N, N) distance matrix (one stable sort per block), no Python loop
    over pairs: O(N^2) memory, meant for the team sizes RL trains on."""
    n = len(x)
    d = x[None, :, :] - x[:, None, :]  # d[i, j] = x_j - x_i
    d2 = np.einsum("ijk,ijk->ij", d, d)
    np.fill_diagonal(d2, np.inf)
    same = groups[:, None] == groups[None, :]
    los = np.zeros((n, n), dtype=bool)
    if len(los_edges):
        e = np.asarray(los_edges)
        los[e[:, 0], e[:, 1]] = True
        los[e[:, 1], e[:, 0]] = True
    rows = np.arange(n)[:, None]
    out = []
    for k, mask in ((k_own, same), (k_other, ~same)):
        block = np.zeros((n, k, 5), dtype=np.float32)
        if k and n > 1:
            dd = np.where(mask, d2, np.inf)
            take = min(k, n - 1)
            j = np.argsort(dd, axis=1, kind="stable")[:, :take]
            valid = np.isfinite(dd[rows, j])
            block[:, :take, 0] = d[rows, j, 0] * valid
            block[:, :take, 1] = d[rows, j, 1] * valid
            block[:, :take, 2] = valid
            block[:, :take, 3] = same[rows, j] & valid
            block[:, :take, 4] = los[rows, j] & valid
        out.append(block)
    return out[0], out[1]


def held_edge_features(x: np.ndarray, edges: np.ndarray | None, h: int, r_comm: float,
                       step: float = 1.0) -> np.ndarray:
    """The held-edge block (N, h, 4) float32 (module docstring) of positions ``x`` (N, 2)
    and tree ``edges`` (T, 2) (``None``: no tree, all zero): for each robot its h incident
    edges with the smallest ``r_comm - |x_j - x_i|``, as ``(dx, dy, margin / step, 1)`` with
    the margin in units of ``step`` (the env: u_max dt) clipped to [-10, 10], ties by partner
    index. Vectorised over the edges (one sort), no Python loop."""
    n = len(x)
    out = np.zeros((n, h, 4), dtype=np.float32)
    if edges is None or len(edges) == 0 or h == 0:
        return out
    e = np.asarray(edges, dtype=np.int64)
    own = np.concatenate([e[:, 0], e[:, 1]])
    other = np.concatenate([e[:, 1], e[:, 0]])
    d = x[other] - x[own]
    margin = r_comm - np.hypot(d[:, 0], d[:, 1])
    order = np.lexsort((other, margin, own))  # by robot, then tightest first, then partner
    own, d, margin = own[order], d[order], margin[order]
    first = np.searchsorted(own, own)  # index of each robot's first entry
    rank = np.arange(len(own)) - first
    keep = rank < h
    own, rank = own[keep], rank[keep]
    out[own, rank, 0] = d[keep, 0]
    out[own, rank, 1] = d[keep, 1]
    out[own, rank, 2] = np.clip(margin[keep] / step, -10.0, 10.0)
    out[own, rank, 3] = 1.0
    return out
