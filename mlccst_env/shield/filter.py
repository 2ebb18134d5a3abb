"""The MLCCST filter (the paper's Algorithm 1) made exact in discrete time: the orchestration.

One call, ``u, report = filt(x, u_hat)`` (unicycles: ``filt(x, u_hat, headings=theta)``), runs
the pipeline, one module per stage, on the robots' *bodies* (:mod:`.motion`: the points
themselves for the single integrator, ``l`` behind the look-ahead points for unicycles):

1. :mod:`.candidates` - candidate edges within the *true* ``r_comm``, exactly occlusion-free
   (``mccst``: range only), each with its own ellipsoid thickness;
2. :mod:`.tree` - the weights and the subgroup-first spanning tree; ``fixed`` computes it on
   the first call after :meth:`MLCCSTFilter.reset` and keeps it;
3. :mod:`.rows` - safety, wall, range and LOS rows (:mod:`.barriers`) for the tree's edges,
   pruned exactly;
4. :mod:`.qp` - the projection, on an exact working set, with its fallbacks;
5. :mod:`.verify` - the predicted next state ``x + dt u`` checked by exact geometry; a step
   that fails is halved (``max_backtracks`` times) and finally set to zero, which keeps the
   state, and with it every exact property, unchanged; ``mlccst`` first re-plans the tree
   without the edges the step broke;
6. :mod:`.report` - :class:`ShieldReport`.

Fallbacks never raise: an infeasible or failed QP is retried with slack on the connectivity
rows (safety stays hard, status ``"relaxed"``), then zero velocity (``"zero"``). A state that is
already unsafe is reported (``report.unsafe_*``, status ``"recovering"``) and steered back
(:mod:`.recovery`). Bad input (shapes, NaN, wrong group labels) raises
:class:`~mlccst_env.errors.InputError`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .. import validation as V
from ..errors import ConfigError, InputError
from ..geometry import Obstacles, as_points
from ..world.dynamics import Dynamics, make_dynamics
from ..world.limits import WorldLimits
from .barriers import Rows
from .candidates import CandidateGraph, candidate_graph, edge_thickness
from .fast import FastPath
from .motion import RobotState, check_headings
from .params import METHODS, ShieldParams, check_compatible, resolve_limits
from .qp import check_solver, solve_active_set, solve_projection, solve_relaxed
from .recovery import describe
from .report import ShieldReport, make_report
from .rows import hold_connectivity, problem_rows
from .setup import FilterSetup
from .tree import select_tree
from .verify import StateCheck, base_check, edge_failures, verify_step

__all__ = ["MLCCSTFilter", "ShieldReport"]


@dataclass(frozen=True)
class _Plan:
    """Rows, QP and verification for one tree (the filter may try two trees per call)."""

    u: np.ndarray
    status: str
    message: str
    rows: Rows
    total: int
    backtracks: int
    failed: np.ndarray
    solver_failures: int = 0


class MLCCSTFilter:
    """Minimally invasive safety and LOS-connectivity filter for N planar robots.

    :param obstacles: :class:`~mlccst_env.geometry.Obstacles`, a list of polygons, or
        ``None`` (no obstacles).
    :param groups: subgroup label (N,) of every robot, integers 0..M-1 (all used).
    :param params: :class:`ShieldParams` (or a dict of overrides); keyword overrides on top.
    :param method: ``"mlccst"`` (tree every call), ``"fixed"`` (tree of the first call),
        ``"mccst"`` (range-only tree, no LOS rows), ``"none"`` (u = u_hat).
    :param workspace: optional (2, 2) box [lower-left, upper-right]; adds wall rows.
    :param limits: the world's :class:`~mlccst_env.world.WorldLimits` (or a dict of them):
        r_comm, r_safe, r_obs, r_wall, u_max, dt, spacing. Defaults when omitted.
        (Deprecated: the same names given as keyword overrides or inside ``params``.)
    :param dynamics: ``"single_integrator"`` (default), ``"unicycle"`` or a
        :class:`~mlccst_env.world.Dynamics`. For unicycles ``x`` are the look-ahead points, the
        call needs ``headings``, and every guarantee is for the bodies.

    Example::

        filt = MLCCSTFilter(obstacles, groups, limits=WorldLimits(r_comm=0.6))
        u, report = filt(x, u_hat)   # x, u_hat: (N, 2)

    or, for a scenario, ``MLCCSTFilter.from_scenario(scenario, method="mlccst")``.
    """

    def __init__(self, obstacles, groups, params=None, method: str = "mlccst", workspace=None,
                 limits: WorldLimits | Mapping | None = None,
                 dynamics: str | Dynamics | None = None, **overrides):
        V.choice("", "method", method, METHODS)
        if params is None or isinstance(params, Mapping):
            params = ShieldParams.from_dict(params or {}, **overrides)
        elif isinstance(params, ShieldParams):
            if overrides:
                params = params.replace(**overrides)
        else:
            raise ConfigError(f"params must be ShieldParams or a dict, got {type(params).__name__}")
        self.params = params
        self.limits = resolve_limits(limits, params.legacy_limits)
        check_compatible(params, self.limits)
        self.method = method
        if method != "none":
            check_solver(params.solver)
        if obstacles is None:  # a free workspace
            obstacles = Obstacles.empty()
        elif not isinstance(obstacles, Obstacles):
            obstacles = Obstacles.from_polygons(obstacles)
        g = np.asarray(groups)
        if g.ndim != 1 or len(g) < 1 or not np.issubdtype(g.dtype, np.integer):
            raise InputError(f"groups must be a 1-d integer array with one label per robot "
                             f"(N >= 1), got {g.dtype} {g.shape}")
        if g.min() < 0 or set(np.unique(g)) != set(range(int(g.max()) + 1)):
            raise InputError(f"groups must use every label 0..M-1, got {sorted(set(g.tolist()))}")
        self.groups = g.astype(np.int64)
        self.n = len(g)
        self.num_groups = int(g.max()) + 1
        self._sizes = np.bincount(self.groups, minlength=self.num_groups)
        self.uses_los = method in ("mlccst", "fixed")
        self.dynamics = make_dynamics(dynamics or "single_integrator")
        self.setup = FilterSetup.build(obstacles, self.limits, params, self.uses_los, workspace,
                                       self.dynamics)
        self._fixed_tree: np.ndarray | None = None
        self._last_u: np.ndarray | None = None
        self.calls = 0
        #: the compiled fast path (:mod:`.fast`), or None where the configuration has none
        #: (unicycles, ``prune=False``, ``verify=False``, a qpsolvers backend by name, method
        #: ``none``); set ``filt.fast_path = None`` to run every call through the Python stages
        self.fast_path: FastPath | None = FastPath.build(self)

    @classmethod
    def from_scenario(cls, scenario, method: str = "mlccst", params=None,
                      dynamics: str | Dynamics | None = None, **overrides) -> MLCCSTFilter:
        """The filter for a :class:`~mlccst_env.scenarios.Scenario`: its obstacles, subgroups,
        workspace and world limits; ``params`` / keyword overrides are the filter's knobs.
        A built-in scenario's name (``"paper"``) is loaded at its default size."""
        from ..scenarios import Scenario, load_scenario

        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        if not isinstance(scenario, Scenario):
            raise InputError(f"from_scenario takes a Scenario or a scenario name, got "
                             f"{type(scenario).__name__}")
        return cls(scenario.obstacles, scenario.groups, params, method,
                   workspace=scenario.workspace, limits=scenario.limits, dynamics=dynamics,
                   **overrides)

    @property
    def obstacles(self) -> Obstacles:
        return self.setup.obstacles

    @property
    def workspace(self) -> np.ndarray | None:
        return self.setup.workspace

    @property
    def speed(self):
        return self.setup.speed

    @property
    def samples(self) -> np.ndarray:
        return self.setup.samples

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget the ``fixed`` tree and the warm start (call at every episode start)."""
        self._fixed_tree = None
        self._last_u = None
        self.calls = 0

    def __call__(self, x, u_hat, headings=None) -> tuple[np.ndarray, ShieldReport]:
        """Filter the nominal joint control ``u_hat`` (N, 2) at controlled points ``x`` (N, 2)
        (and ``headings`` (N,) for unicycles); returns ``(u, report)``."""
        if headings is not None:
            headings = check_headings(headings, self.n)
        # with a fast path its kernel checks that every entry is finite (and the error names
        # the first that is not): here only the shapes
        finite = self.fast_path is not None and self.method != "none"
        return self.filter_checked(as_points(x, "x", self.n, finite=not finite),
                                   as_points(u_hat, "u_hat", self.n, finite=not finite),
                                   headings)

    def filter_checked(self, x: np.ndarray, u_hat: np.ndarray,
                       headings=None) -> tuple[np.ndarray, ShieldReport]:
        """:meth:`__call__` for inputs already validated (finite C-contiguous float64 (N, 2),
        as the env's state and action conversion give them): what the wrappers call."""
        unicycle = self.dynamics.projection_distance != 0
        # single integrator: the bodies are the points, and headings are of no use
        state = RobotState.of(x, headings, self.dynamics) if unicycle else None
        t0 = time.perf_counter()
        self.calls += 1
        if self.method == "none":
            empty = np.zeros((0, 2), dtype=np.int64)
            return u_hat.copy(), make_report(self.method, "unfiltered", u_hat, u_hat, empty,
                                             empty, self.groups, self.speed, t0)
        if self.fast_path is not None:
            fast = self.fast_path.run(self, x if state is None else state.bodies,
                                      None if state is None else state.dirs, u_hat, t0)
            if fast is not None:
                return fast
        if state is None:
            state = RobotState.of(x, None, self.dynamics)
        empty = np.zeros((0, 2), dtype=np.int64)
        c = state.bodies
        base = base_check(c, self.setup)
        graph = candidate_graph(c, self.setup)
        t1 = time.perf_counter()
        tree, delta, broken = self._tree(c, state.body_velocity(u_hat), graph)
        if broken is None:
            broken_edges, live, live_delta = empty, tree, delta
        else:
            broken_edges, live, live_delta = tree[broken], tree[~broken], delta[~broken]
        t2 = time.perf_counter()
        plan = self._plan(state, u_hat, live, live_delta, base)
        # a step that breaks an enforced edge: re-plan the tree without the edges it broke
        # (mlccst only; the tree may change every step), keep whichever step verifies best
        for _ in range(2):
            if not (plan.backtracks and self.method == "mlccst" and len(plan.failed)):
                break
            graph = graph.without(plan.failed)
            tree2, delta2, _ = self._tree(c, state.body_velocity(u_hat), graph)
            if len(tree2) < len(tree) or (self._spanned(tree) & ~self._spanned(tree2)).any():
                break  # without those edges the tree would not span what it spanned: the team
                # or a subgroup (a tree that spans the team through a cross edge instead of
                # the subgroup's own link lets that subgroup disconnect)
            plan2 = self._plan(state, u_hat, tree2, delta2, base)
            if plan2.backtracks >= plan.backtracks:
                break
            tree, plan = tree2, plan2
        self._last_u = plan.u.ravel().copy()
        t3 = time.perf_counter()
        rep = make_report(self.method, plan.status, plan.u, u_hat, tree, broken_edges,
                          self.groups, self.speed, t0, sizes=self._sizes,
                          rows_total=plan.total, rows_kept=len(plan.rows),
                          row_counts=plan.rows.counts(), num_candidates=len(graph),
                          num_penalised=int(graph.penalised.sum()), backtracks=plan.backtracks,
                          message=plan.message, unsafe=base,
                          solver_failures=plan.solver_failures)
        rep.time_graph, rep.time_tree, rep.time_qp = t1 - t0, t2 - t1, t3 - t2
        return plan.u, rep

    # ------------------------------------------------------------------ stages
    def _spanned(self, tree: np.ndarray) -> np.ndarray:
        """Bool (M,): ``tree`` (a forest) spans subgroup m (has sizes[m] - 1 edges inside)."""
        g = self.groups
        inside = g[tree[:, 0]] == g[tree[:, 1]]
        return np.bincount(g[tree[inside, 0]], minlength=self.num_groups) == self._sizes - 1

    def _tree(self, bodies, v_hat, graph: CandidateGraph):
        """(tree (T, 2), thickness (T,), broken (T,) bool or None: none broken): the enforced
        edges this call, for bodies (N, 2) moving at ``v_hat`` (N, 2) under the nominal
        control."""
        if self.method == "fixed" and self._fixed_tree is not None:
            tree = self._fixed_tree
            delta, _ = edge_thickness(bodies, tree, self.setup)
            return tree, delta, edge_failures(bodies, tree, self.setup)
        tree, index = select_tree(bodies, v_hat, graph, self.groups, self.setup)
        if self.method == "fixed":
            self._fixed_tree = tree
        return tree, graph.delta[index], None

    def _plan(self, state: RobotState, u_hat, live: np.ndarray, delta: np.ndarray,
              base: StateCheck) -> _Plan:
        """Rows for the intact tree edges ``live``, the QP with its tiers, and the exact check
        of the step.

        Tiers, each only when the one before is infeasible (or, for ``held``, not verified):
        the QP as posed (status ``optimal``, ``backtracked``, ``stopped``); the QP with the
        connectivity rows that zero velocity violates asking for recovery at no more than
        ``recovery_speed * u_max`` instead of ``gamma |h|`` (``held``: a barrier the robots
        cannot restore at the paper's rate; the step is still verified exactly); the QP with
        slack on the connectivity rows (``relaxed``); zero velocity (``zero``).
        """
        p, setup = self.params, self.setup
        problem = problem_rows(state, live, delta, setup, base)
        rows, total = problem.rows, problem.total
        solve = solve_active_set if p.prune else solve_projection
        target = u_hat
        if problem.slide is not None:
            # unicycles: a body can only move along its heading, so a robot driving straight at
            # an obstacle or a neighbour would stop there (the rows leave its turn free, but
            # nothing asks for one). First the bodies' motion as if they could slide (the same
            # rows before the body map); then the closest admissible u to *that*, whose
            # sideways part turns each robot toward the sliding direction.
            slid = solve(u_hat, problem.slide, setup.speed, p.solver)
            if slid.found and slid.u is not None:
                target = slid.u
        notes: list[str] = []
        failures = 0

        def why(res, what: str) -> str:
            """The note for a tier without a solution: the solver's failure or the QP's."""
            nonlocal failures
            kind = "solver failed" if res.solver_failed else "infeasible"
            failures += int(res.solver_failed)
            return f"{what} {kind} ({res.message})" if res.message else f"{what} {kind}"

        res = solve(target, rows, setup.speed, p.solver, initvals=self._last_u)
        plan = None
        if res.found and res.u is not None:
            plan, _ = self._checked(state, res.u, live, base, "optimal", rows, total)
        else:
            notes.append(why(res, "QP"))
            held = hold_connectivity(rows, rate=p.recovery_speed * setup.limits.u_max)
            res = solve(target, held, setup.speed, p.solver, initvals=self._last_u)
            clean = False
            if res.found and res.u is not None:
                plan, clean = self._checked(state, res.u, live, base, "held", held, total)
                if not clean:  # not verified as it is: the relaxed QP may be
                    notes.append("held QP not verified")
            else:
                notes.append(why(res, "held QP"))
            if not clean:
                res = solve_relaxed(u_hat, rows, setup.speed, p.solver, p.slack_weight)
                if res.found and res.u is not None:
                    relaxed, _ = self._checked(state, res.u, live, base, "relaxed", rows,
                                               total)
                    if plan is None or relaxed.status != "zero":
                        plan = relaxed
                    notes.append("connectivity rows relaxed")
                else:
                    notes.append(why(res, "relaxed QP"))
        if plan is None:
            plan = _Plan(np.zeros_like(u_hat), "zero", "zero velocity", rows, total, 0,
                         live[:0])
        message = "; ".join(m for m in (*notes, plan.message) if m)
        status = plan.status
        if base.unsafe:  # say so, whatever the QP did; "recovering" when it solved
            status = "recovering" if status in ("optimal", "backtracked", "stopped") else status
            message = "; ".join(m for m in (describe(base), message) if m)
        return _Plan(plan.u, status, message, plan.rows, total, plan.backtracks, plan.failed,
                     failures)

    def _checked(self, state: RobotState, u_qp: np.ndarray, live: np.ndarray,
                 base: StateCheck, status: str, rows: Rows, total: int) -> tuple[_Plan, bool]:
        """The QP's u, inside the speed set, checked exactly (``verify``): the plan of one
        tier (status ``status``, or ``backtracked`` / ``stopped`` / ``zero``) and whether its
        step passed for every robot."""
        p, setup = self.params, self.setup
        u = setup.speed.project(u_qp)
        if not p.verify:
            return _Plan(u, status, "", rows, total, 0, live[:0]), True
        v = verify_step(state, u, live, setup, base)
        if not v.passed:
            return _Plan(v.step, "zero", "no verified step; zero velocity", rows, total,
                         v.halvings, v.failed_edges), False
        if len(v.stopped):
            note = f"robots {v.stopped[:10].tolist()} stopped: no verified step of theirs"
            return _Plan(v.step, "stopped" if status == "optimal" else status, note, rows,
                         total, v.halvings, v.failed_edges), False
        backtracked = v.halvings and status == "optimal"
        return _Plan(v.step, "backtracked" if backtracked else status, "", rows, total,
                     v.halvings, v.failed_edges), True
