"""The MLCCST filter (the paper's Algorithm 1) made exact in discrete time.

One call, ``u, report = filt(x, u_hat)``, runs three stages:

1. **graph** - candidate edges: pairs within the *true* ``r_comm`` that are exactly
   occlusion-free (``mccst``: range only). Each LOS candidate gets its own ellipsoid thickness
   ``delta_ij = clip(clearance_fraction * clearance_ij, delta_floor, delta)`` from its exact
   clearance to the obstacles, so an edge that is really clear (a door narrower than 2 delta)
   holds no sample in its ellipsoid and is not penalised.
2. **tree** - the weights and the subgroup-first spanning tree (``shield.tree``); ``fixed``
   computes it on the first call after :meth:`MLCCSTFilter.reset` and keeps it.
3. **QP** - safety, wall, range and LOS rows (``shield.barriers``) for the tree's edges, pruned
   exactly, solved with qpsolvers. Then the predicted next state ``x + dt u`` is *verified by
   exact geometry* (no new collision, every enforced edge in range and occlusion-free); if a
   row's linearisation was not enough, the step is halved (``max_backtracks`` times) and finally
   set to zero, which keeps the state, and with it every exact property, unchanged.

Fallbacks never raise: an infeasible or failed QP is retried with slack on the connectivity
rows (safety stays hard, status ``"relaxed"``), then zero velocity (``"zero"``). Bad input
(shapes, NaN, wrong group labels) raises :class:`~mlccst_env.errors.InputError`.

Statuses: ``"optimal"`` (QP solved, next state verified), ``"backtracked"`` (a shortened step
was verified), ``"relaxed"``, ``"zero"``, ``"unfiltered"`` (method ``none``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..errors import ConfigError, InputError
from ..geometry import Obstacles, as_points
from ..graph import range_edges
from . import barriers as B
from .ellipsoid import los_barrier
from .params import METHODS, ShieldParams
from .qp import check_solver, solve_active_set, solve_projection, solve_relaxed
from .tree import connectivity_weights, los_weights, spanning_tree

__all__ = ["MLCCSTFilter", "ShieldReport"]

GEOM_TOL = 1e-9  # metres; exact-geometry checks allow this much round-off
FALLBACK_STATUSES = ("relaxed", "zero")


@dataclass
class ShieldReport:
    """What one filter call did. Arrays are fresh copies; times are in seconds.

    :ivar edges: enforced tree edges (T, 2), T <= N - 1 (T = N - 1 when the tree spans).
    :ivar broken_edges: enforced edges (B, 2) already out of range / occluded at the call's
        state (only possible for ``fixed``, or from a start that was not connected); no row can
        restore them, so they get none.
    :ivar rows_total: rows of the unpruned problem; ``rows_kept``: rows handed to the solver.
    :ivar deviation: (1/N) sum_i |u_i - u_hat_i|^2; ``deviation_per_robot`` (N,).
    """

    method: str
    status: str
    edges: np.ndarray
    broken_edges: np.ndarray
    rows_total: int
    rows_kept: int
    row_counts: dict
    deviation: float
    deviation_per_robot: np.ndarray
    intervened: bool
    spans_team: bool
    spans_subgroups: np.ndarray
    num_candidates: int
    num_penalised: int
    backtracks: int
    time_graph: float = 0.0
    time_tree: float = 0.0
    time_qp: float = 0.0
    time_total: float = 0.0
    message: str = ""

    @property
    def fallback(self) -> bool:
        """True when the QP could not be used as is (relaxed or zero velocity)."""
        return self.status in FALLBACK_STATUSES

    def info(self) -> dict:
        """The deterministic fields (no timings), for ``infos``."""
        return {
            "status": self.status,
            "intervened": self.intervened,
            "deviation": self.deviation,
            "spans_team": self.spans_team,
            "spans_subgroups": bool(np.all(self.spans_subgroups)),
            "num_broken_edges": len(self.broken_edges),
            "backtracks": self.backtracks,
        }


@dataclass
class _Plan:
    u: np.ndarray
    status: str
    message: str
    rows: object
    total: int
    backtracks: int
    failed: np.ndarray


@dataclass
class _Graph:
    edges: np.ndarray
    delta: np.ndarray
    penalised: np.ndarray
    delta_tree: np.ndarray = field(default_factory=lambda: np.zeros(0))


class MLCCSTFilter:
    """Minimally invasive safety and LOS-connectivity filter for N planar robots.

    :param obstacles: :class:`~mlccst_env.geometry.Obstacles` or a list of polygons.
    :param groups: subgroup label (N,) of every robot, integers 0..M-1 (all used).
    :param params: :class:`ShieldParams` (or a dict of overrides); keyword overrides on top.
    :param method: ``"mlccst"`` (tree every call), ``"fixed"`` (tree of the first call),
        ``"mccst"`` (range-only tree, no LOS rows), ``"none"`` (u = u_hat).
    :param workspace: optional (2, 2) box [lower-left, upper-right]; adds wall rows.

    Example::

        filt = MLCCSTFilter(obstacles, groups, method="mlccst")
        u, report = filt(x, u_hat)   # x, u_hat: (N, 2)
    """

    def __init__(self, obstacles, groups, params=None, method: str = "mlccst", workspace=None,
                 **overrides):
        if method not in METHODS:
            raise ConfigError(f"unknown method {method!r}; expected one of {METHODS}")
        if isinstance(params, dict) or params is None:
            params = ShieldParams.from_dict(params or {}, **overrides)
        elif overrides:
            params = params.replace(**overrides)
        if not isinstance(params, ShieldParams):
            raise ConfigError(f"params must be ShieldParams or a dict, got {type(params).__name__}")
        self.params = params
        self.method = method
        if method != "none":
            check_solver(params.solver)
        if not isinstance(obstacles, Obstacles):
            obstacles = Obstacles.from_polygons(obstacles)
        self.obstacles = obstacles
        g = np.asarray(groups)
        if g.ndim != 1 or len(g) < 1 or not np.issubdtype(g.dtype, np.integer):
            raise InputError(f"groups must be a 1-d integer array, got {g.dtype} {g.shape}")
        if g.min() < 0 or set(np.unique(g)) != set(range(int(g.max()) + 1)):
            raise InputError(f"groups must use every label 0..M-1, got {sorted(set(g.tolist()))}")
        self.groups = g.astype(np.int64)
        self.n = len(g)
        self.num_groups = int(g.max()) + 1
        self.workspace = None if workspace is None else as_points(workspace, "workspace", 2)
        self.speed = B.SpeedSet(params.u_max, params.speed_limit, params.polygon_sides)
        self.samples = self.obstacles.sample_boundary(params.spacing)
        self._sample_tree = cKDTree(self.samples) if len(self.samples) else None
        self._sample_mean = self.samples.mean(0) if len(self.samples) else np.zeros(2)
        self._sample_cov = (np.cov(self.samples.T, bias=True) if len(self.samples) > 1
                            else np.zeros((2, 2)))
        # thinnest ellipsoid for which no obstacle edge can pass between two samples unseen
        # (needs spacing < 2 w at the thinnest point a robot r_obs from an obstacle allows)
        lr = params.r_obs / params.r_comm
        self.delta_floor = 0.5 * params.spacing / np.sqrt(max(1 - (1 - 2 * lr) ** 2, 1e-12))
        self.uses_los = method in ("mlccst", "fixed")
        self._fixed_tree: np.ndarray | None = None
        self._last_u: np.ndarray | None = None
        self.calls = 0

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget the ``fixed`` tree and the warm start (call at every episode start)."""
        self._fixed_tree = None
        self._last_u = None
        self.calls = 0

    def __call__(self, x, u_hat) -> tuple[np.ndarray, ShieldReport]:
        x = as_points(x, "x", self.n)
        u_hat = as_points(u_hat, "u_hat", self.n)
        t0 = time.perf_counter()
        self.calls += 1
        if self.method == "none":
            return u_hat.copy(), self._report("unfiltered", u_hat, u_hat, np.zeros((0, 2), int),
                                              np.zeros((0, 2), int), 0, 0, {}, 0, 0, 0, t0)
        graph = self._candidates(x)
        t1 = time.perf_counter()
        tree, broken = self._tree(x, u_hat, graph)
        t2 = time.perf_counter()
        plan = self._plan(x, u_hat, graph, tree, broken)
        # a step that breaks an enforced edge: re-plan the tree without the edges it broke
        # (mlccst only; the tree may change every step), keep whichever step verifies best
        for _ in range(2):
            if not (plan.backtracks and self.method == "mlccst" and len(plan.failed)):
                break
            keep = ~_rows_in(graph.edges, plan.failed)
            graph = _Graph(graph.edges[keep], graph.delta[keep], graph.penalised[keep])
            tree2, _ = self._tree(x, u_hat, graph)
            if len(tree2) < len(tree):
                break  # without those edges the tree would not span what it spanned
            plan2 = self._plan(x, u_hat, graph, tree2, broken)
            if plan2.backtracks >= plan.backtracks:
                break
            tree, plan = tree2, plan2
        u, status, message, rows, total, backtracks = (
            plan.u, plan.status, plan.message, plan.rows, plan.total, plan.backtracks)
        self._last_u = u.ravel().copy()
        t3 = time.perf_counter()
        rep = self._report(status, u, u_hat, tree, broken, total, len(rows), rows.counts(),
                           len(graph.edges), int(graph.penalised.sum()), backtracks, t0)
        rep.time_graph, rep.time_tree, rep.time_qp = t1 - t0, t2 - t1, t3 - t2
        rep.message = message
        return u, rep

    # ------------------------------------------------------------------ stages
    def _plan(self, x, u_hat, graph, tree, broken) -> _Plan:
        """Rows for ``tree``, the QP (with its fallbacks) and the exact check of the step."""
        p = self.params
        live = tree if len(broken) == 0 else tree[~_rows_in(tree, broken)]
        rows, total = self._rows(x, live, graph)
        solve = solve_active_set if p.prune else solve_projection
        res = solve(u_hat, rows, self.speed, p.solver, initvals=self._last_u)
        status, message = "optimal", ""
        if not res.found:
            res = solve_relaxed(u_hat, rows, self.speed, p.solver, p.slack_weight)
            status = "relaxed"
            message = "QP infeasible or failed; connectivity rows relaxed"
        if res.found:
            u = self.speed.project(res.u)
        else:
            u, status = np.zeros_like(u_hat), "zero"
            message = "QP and relaxed QP failed; zero velocity"
        backtracks, failed = 0, live[:0]
        if p.verify and status != "zero":
            u, backtracks, failed = self._verify(x, u, live)
            if backtracks > p.max_backtracks:
                status, message = "zero", "no verified step; zero velocity"
            elif backtracks and status == "optimal":
                status = "backtracked"
        return _Plan(u, status, message, rows, total, backtracks, failed)

    def _candidates(self, x) -> _Graph:
        p = self.params
        edges = range_edges(x, p.r_comm)
        if not self.uses_los:
            z = np.zeros(len(edges))
            return _Graph(edges, z + p.delta, z.astype(bool))
        xi, xj = x[edges[:, 0]], x[edges[:, 1]]
        occluded = self.obstacles.segments_occluded(xi, xj)
        edges, xi, xj = edges[~occluded], xi[~occluded], xj[~occluded]
        delta, penalised = self._thickness(x, edges)
        return _Graph(edges, delta, penalised)

    def _thickness(self, x, edges):
        """Per-edge ellipsoid thickness (E,) and whether a sample is inside it (E,).

        ``delta_ij = clip(clearance_fraction * clearance, delta_floor, delta)``. Every point of
        an ellipsoid of half-width delta_ij is within delta_ij of the segment, so unless the
        thickness was raised to ``delta_floor`` (the thinnest ellipsoid the sample spacing can
        see an obstacle corner through, about 2 cm by default) no boundary sample is inside;
        only those clamped edges are tested sample by sample. An edge with a sample inside is
        penalised (the paper's epsilon): ranked last in its block, and its LOS rows push the
        segment away from that sample.
        """
        p = self.params
        if len(edges) == 0 or self._sample_tree is None:
            return np.full(len(edges), p.delta), np.zeros(len(edges), dtype=bool)
        xi, xj = x[edges[:, 0]], x[edges[:, 1]]
        cap = p.delta / p.clearance_fraction  # larger clearances give delta anyway
        clearance = self.obstacles.segment_clearance(xi, xj, cap=cap, clear=self.uses_los)
        thin = p.clearance_fraction * clearance
        delta = np.clip(thin, self.delta_floor, p.delta)
        penalised = np.zeros(len(edges), dtype=bool)
        clamped = np.flatnonzero(thin < self.delta_floor)
        if len(clamped):
            p0 = 0.5 * (xi[clamped] + xj[clamped])
            reach = np.maximum(0.5 * np.linalg.norm(xj[clamped] - xi[clamped], axis=1),
                               delta[clamped])
            m = cKDTree(p0).sparse_distance_matrix(self._sample_tree, float(reach.max()),
                                                   output_type="ndarray")
            e_idx, o = m["i"].astype(np.int64), m["j"].astype(np.int64)
            keep = m["v"] <= reach[e_idx]
            e_idx, o = clamped[e_idx[keep]], o[keep]
            if len(e_idx):
                h, _, _ = los_barrier(self.samples[o], xi[e_idx], xj[e_idx], delta[e_idx])
                penalised[e_idx[h < 0]] = True
        return delta, penalised

    def _tree(self, x, u_hat, graph: _Graph):
        p = self.params
        empty = np.zeros((0, 2), dtype=np.int64)
        if self.method == "fixed" and self._fixed_tree is not None:
            tree = self._fixed_tree
            xi, xj = x[tree[:, 0]], x[tree[:, 1]]
            broken = np.linalg.norm(xi - xj, axis=1) > p.r_comm + GEOM_TOL
            broken |= self.obstacles.segments_occluded(xi, xj)
            # the fixed edges need thickness too
            graph.delta_tree, _ = self._thickness(x, tree)
            return tree, tree[broken]
        w = connectivity_weights(x, u_hat, graph.edges, p.r_comm, p.gamma)
        if self.uses_los and len(self.samples):
            w = w + los_weights(x, u_hat, graph.edges, graph.delta, self._sample_mean,
                                self._sample_cov, p.gamma)
        tree = spanning_tree(self.n, graph.edges, self.groups, w, graph.penalised)
        if self.method == "fixed":
            self._fixed_tree = tree
        # thickness of the tree's own edges
        idx = _index_of(graph.edges, tree)
        graph.delta_tree = graph.delta[idx]
        return tree, empty

    def _rows(self, x, tree, graph: _Graph):
        p = self.params
        prune = p.prune
        f = len(self.samples)
        parts = [B.safety_rows(x, p.r_safe, p.gamma, p.u_max, prune)]
        total = self.n * (self.n - 1) // 2
        if f:
            parts.append(B.obstacle_rows(x, self.samples, p.r_obs_samples, p.gamma, p.u_max,
                                         prune, self._sample_tree))
            total += self.n * f
        if self.workspace is not None:
            parts.append(B.wall_rows(x, self.workspace, p.r_wall, p.gamma))
            total += 4 * self.n
        if len(tree):
            parts.append(B.range_rows(x, tree, p.r_comm, p.gamma, p.range_margin))
            total += len(tree)
            if self.uses_los and f:
                delta = graph.delta_tree
                if len(delta) != len(tree):  # broken fixed edges were removed
                    delta, _ = self._thickness(x, tree)
                # curvature margin, capped at half of what u = 0 leaves at the nearest sample
                # (h >= 1 / clearance_fraction^2 - 1 there), so u = 0 always satisfies it
                h_min = 1.0 / p.clearance_fraction**2 - 1.0
                margin = np.minimum(p.los_margin * (p.dt * p.pair_speed / delta) ** 2,
                                    0.5 * p.gamma * h_min)
                parts.append(B.los_rows(x, tree, delta, self.samples, p.gamma, p.u_max, margin,
                                        p.los_derivative, prune, self._sample_tree))
                total += len(tree) * f
        rows, _ = B.build_rows(x, parts, self.speed, prune)
        return rows, total

    def _verify(self, x, u, tree):
        """Exact check of x + dt u; halve u until it passes.

        Returns the step, the halvings used, and the tree edges (F, 2) the full step broke."""
        p = self.params
        # at x itself every live tree edge is in range and clear (candidates are, broken fixed
        # edges were dropped), so only the safety flags can already be set there
        base = self._violations(x, tree[:0])
        base = np.concatenate([base, np.zeros(len(tree), dtype=bool)])
        step = u
        failed = tree[:0]
        for k in range(p.max_backtracks + 1):
            bad = self._violations(x + p.dt * step, tree) & ~base
            if k == 0:
                failed = tree[bad[3:]]
            if not np.any(bad):
                return step, k, failed
            step = 0.5 * step
        return np.zeros_like(u), p.max_backtracks + 1, failed

    def _violations(self, x, tree) -> np.ndarray:
        """Bool flags: [collision, obstacle, wall, edges...] at state x (exact geometry)."""
        p = self.params
        close = cKDTree(x).query_pairs(p.r_safe - GEOM_TOL, output_type="ndarray")
        flags = [len(close) > 0]
        if self.obstacles.num_polygons:
            near = self.obstacles.distance(x, cap=p.r_obs) < p.r_obs - GEOM_TOL
            flags.append(bool(np.any(near)))
        else:
            flags.append(False)
        if self.workspace is not None:
            lo, hi = self.workspace[0] + p.r_wall, self.workspace[1] - p.r_wall
            flags.append(bool(np.any((x < lo - GEOM_TOL) | (x > hi + GEOM_TOL))))
        else:
            flags.append(False)
        if len(tree):
            xi, xj = x[tree[:, 0]], x[tree[:, 1]]
            bad = np.linalg.norm(xi - xj, axis=1) > p.r_comm + GEOM_TOL
            if self.uses_los:
                bad |= self.obstacles.segments_occluded(xi, xj)
            flags.extend(bad.tolist())
        return np.array(flags, dtype=bool)

    # ------------------------------------------------------------------ report
    def _report(self, status, u, u_hat, tree, broken, total, kept, counts, ncand, npen, bt, t0):
        dev = ((u - u_hat) ** 2).sum(1)
        # intervened: changed beyond what the speed limit alone does to u_hat
        change = np.abs(u - self.speed.project(u_hat)).max(initial=0.0)
        # a tree (forest) is acyclic, so its induced subgraph on a subgroup of n_m robots spans
        # that subgroup exactly when it has n_m - 1 edges
        spans_team = len(tree) == self.n - 1
        sizes = np.bincount(self.groups, minlength=self.num_groups)
        gi = self.groups[tree[:, 0]]
        intra = gi == self.groups[tree[:, 1]]
        spans_sub = np.bincount(gi[intra], minlength=self.num_groups) == sizes - 1
        return ShieldReport(
            method=self.method, status=status, edges=tree.copy(), broken_edges=broken.copy(),
            rows_total=int(total), rows_kept=int(kept), row_counts=counts,
            deviation=float(dev.mean()), deviation_per_robot=dev,
            intervened=bool(change > 1e-6) and status != "unfiltered",
            spans_team=bool(spans_team), spans_subgroups=spans_sub, num_candidates=int(ncand),
            num_penalised=int(npen), backtracks=int(bt), time_total=time.perf_counter() - t0,
        )


def _index_of(edges: np.ndarray, subset: np.ndarray) -> np.ndarray:
    """Row index in ``edges`` (E, 2) of every row of ``subset`` (T, 2) (all must be present)."""
    if len(subset) == 0:
        return np.zeros(0, dtype=np.int64)
    key = edges[:, 0] * (edges.max() + 1) + edges[:, 1]
    sub = subset[:, 0] * (edges.max() + 1) + subset[:, 1]
    order = np.argsort(key)
    return order[np.searchsorted(key, sub, sorter=order)]


def _rows_in(edges: np.ndarray, subset: np.ndarray) -> np.ndarray:
    """Bool (E,): row of ``edges`` occurs in ``subset``."""
    if len(subset) == 0:
        return np.zeros(len(edges), dtype=bool)
    return (edges[:, None, :] == subset[None, :, :]).all(-1).any(1)
