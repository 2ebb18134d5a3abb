"""Stage 6 of the filter: what one call did, :class:`ShieldReport`.

Statuses (:data:`STATUSES`): ``"optimal"`` (QP solved, next state verified), ``"backtracked"``
(a shortened step was verified), ``"stopped"`` (no shortened step passed; the robots its
failures involve were held at zero velocity and the others' step verified, named in
``message``), ``"held"`` (the QP was infeasible as posed; solved with the connectivity rows
that zero velocity violates asking for recovery at no more than ``recovery_speed * u_max``; the
next state is still verified exactly; any dynamics), ``"recovering"`` (the state was already
unsafe - robots closer than r_safe, inside or too near an obstacle, outside the workspace - and
the QP steers back; the robots are named in ``unsafe_*`` and ``message``), ``"relaxed"``
(connectivity rows relaxed, safety hard), ``"zero"`` (zero velocity), ``"unfiltered"`` (method
``none``). ``relaxed`` and ``zero`` are the fallbacks (:data:`FALLBACK_STATUSES`).

Flat infos (:meth:`ShieldReport.info`, what ``MLCCSTShield`` puts into ``infos[agent]``): numeric
scalars only, so every RL framework can spec them (TorchRL stores each as float32). The status
is an integer code (:data:`STATUS_CODES`, the order of :data:`STATUSES`; :data:`NO_STATUS` = -1
before the first filter call of an episode; :func:`status_name` decodes):

====  ===============
code  status
====  ===============
-1    (reset: no filter call yet)
0     ``optimal``
1     ``backtracked``
2     ``stopped``
3     ``held``
4     ``recovering``
5     ``relaxed``
6     ``zero``
7     ``unfiltered``
====  ===============

Per robot (:data:`INFO_KEYS`): ``shield_status``, ``shield_intervened`` (the team's command
was changed beyond the speed limit), ``shield_corrected`` (this robot's was),
``shield_fallback``, ``shield_unsafe`` (the call's state already broke a safety limit),
``shield_deviation`` (this robot's ``|u_i - u_hat_i|^2``),
``shield_spans_team``, ``shield_spans_subgroup`` (this robot's subgroup), ``shield_backtracks``,
``shield_num_edges`` (enforced tree edges), ``shield_num_broken_edges``,
``shield_solver_failures`` (QP backend calls of this filter call that failed - raised,
returned nothing usable, stopped without a verdict - as opposed to QPs proved infeasible, so
a broken backend is told apart from a hard geometry). The team's
(:data:`TEAM_INFO_KEYS`, the centralised Gymnasium view) has ``shield_deviation`` = the team
mean, ``shield_num_corrected`` (how many robots were corrected) instead of
``shield_corrected`` and ``shield_spans_subgroups`` (every subgroup) instead of
``shield_spans_subgroup``.
:func:`neutral_info` gives the same keys with the values of "nothing filtered yet" (status -1,
flags False, numbers 0) for ``reset()``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import kernels as K
from .speed import SpeedSet

__all__ = ["CORRECTED_TOL", "FALLBACK_STATUSES", "INFO_KEYS", "NO_STATUS", "STATUSES",
           "STATUS_CODES", "TEAM_INFO_KEYS", "ShieldReport", "make_report", "neutral_info",
           "status_name"]

STATUSES = ("optimal", "backtracked", "stopped", "held", "recovering", "relaxed", "zero",
            "unfiltered")
FALLBACK_STATUSES = ("relaxed", "zero")
#: integer code of each status in the flat infos (``infos[agent]["shield_status"]``)
STATUS_CODES: dict[str, int] = {name: code for code, name in enumerate(STATUSES)}
#: ``shield_status`` before the first filter call of an episode (the reset infos)
NO_STATUS = -1

#: a robot counts as corrected when a component of its command changed by more than this (m/s)
#: beyond what the speed limit alone does to it
CORRECTED_TOL = 1e-6

#: per-robot flat info keys and their neutral (reset) values
_NEUTRAL: dict[str, bool | int | float] = {
    "shield_status": NO_STATUS, "shield_intervened": False, "shield_corrected": False,
    "shield_fallback": False,
    "shield_unsafe": False, "shield_deviation": 0.0, "shield_spans_team": False,
    "shield_spans_subgroup": False, "shield_backtracks": 0, "shield_num_edges": 0,
    "shield_num_broken_edges": 0, "shield_solver_failures": 0}
INFO_KEYS: tuple[str, ...] = tuple(_NEUTRAL)
_TEAM_NAMES = {"shield_spans_subgroup": "shield_spans_subgroups",
               "shield_corrected": "shield_num_corrected"}
TEAM_INFO_KEYS: tuple[str, ...] = tuple(_TEAM_NAMES.get(k, k) for k in INFO_KEYS)


def status_name(code: int) -> str:
    """The status of a ``shield_status`` code (``"reset"`` for :data:`NO_STATUS`); accepts the
    float32 TorchRL stores."""
    c = int(code)
    if c == NO_STATUS:
        return "reset"
    if not 0 <= c < len(STATUSES) or c != code:
        raise ValueError(f"not a shield status code: {code!r} (codes: {STATUS_CODES})")
    return STATUSES[c]


def neutral_info(team: bool = False) -> dict:
    """The flat info keys (:data:`INFO_KEYS`, or :data:`TEAM_INFO_KEYS` with ``team``) with
    their reset values: status :data:`NO_STATUS`, flags False, numbers 0."""
    if not team:
        return dict(_NEUTRAL)
    return {_TEAM_NAMES.get(k, k): 0 if k == "shield_corrected" else v
            for k, v in _NEUTRAL.items()}


@dataclass
class ShieldReport:
    """What one filter call did. Arrays are fresh copies; times are in seconds (a call on
    the compiled fast path, ``shield/fast.py``, runs every stage in one kernel: its time is
    ``time_qp``, and ``time_graph`` / ``time_tree`` are 0).

    :ivar edges: enforced tree edges (T, 2), T <= N - 1 (T = N - 1 when the tree spans).
    :ivar broken_edges: enforced edges (B, 2) already out of range / occluded at the call's
        state (only possible for ``fixed``, or from a start that was not connected); no row can
        restore them, so they get none.
    :ivar rows_total: rows of the unpruned problem; ``rows_kept``: rows handed to the solver.
    :ivar deviation: (1/N) sum_i |u_i - u_hat_i|^2; ``deviation_per_robot`` (N,).
    :ivar intervened: u differs from what the speed limit alone makes of u_hat (some robot's
        command changed by more than 1e-6 m/s in a component); ``corrected`` (N,) bool says
        whose.
    :ivar spans_team, spans_subgroups: the tree spans the team / each subgroup (M,).
    :ivar message: why a fallback was taken or what was already unsafe (empty when optimal);
        a tier without a solution is named with its cause, ``infeasible`` or ``solver failed``.
    :ivar solver_failures: tiers of this call whose backend failed (not infeasible).
    :ivar unsafe_pairs: robot pairs (P, 2) already closer than r_safe at the call's state;
        ``unsafe_obstacle``: robots (K,) inside or within r_obs of an obstacle;
        ``unsafe_wall``: robots (W,) outside the shrunk workspace (all empty normally).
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
    corrected: np.ndarray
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
    solver_failures: int = 0
    unsafe_pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    unsafe_obstacle: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    unsafe_wall: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def unsafe(self) -> bool:
        """The call's state already broke a safety limit (see ``unsafe_*``)."""
        return bool(len(self.unsafe_pairs) or len(self.unsafe_obstacle)
                    or len(self.unsafe_wall))

    @property
    def fallback(self) -> bool:
        """True when the QP could not be used as is (relaxed or zero velocity)."""
        return self.status in FALLBACK_STATUSES

    @property
    def status_code(self) -> int:
        """:data:`STATUS_CODES` of :attr:`status`."""
        return STATUS_CODES[self.status]

    def info(self, robot: int | None = None, group: int | None = None) -> dict:
        """The flat, numeric, deterministic figures (no timings) for ``infos`` (module
        docstring): the team's (:data:`TEAM_INFO_KEYS`), or with ``robot`` (and its subgroup
        ``group``) that robot's (:data:`INFO_KEYS`: own deviation and subgroup flag)."""
        out: dict[str, bool | int | float] = {
            "shield_status": self.status_code,
            "shield_intervened": bool(self.intervened),
            **({"shield_num_corrected": int(np.count_nonzero(self.corrected))} if robot is None
               else {"shield_corrected": bool(self.corrected[robot])}),
            "shield_fallback": self.fallback,
            "shield_unsafe": self.unsafe,
            "shield_deviation": float(self.deviation) if robot is None
            else float(self.deviation_per_robot[robot]),
            "shield_spans_team": bool(self.spans_team),
        }
        if robot is None:
            out["shield_spans_subgroups"] = bool(np.all(self.spans_subgroups))
        else:
            if group is None:
                raise ValueError("info(robot) needs the robot's subgroup too: info(robot, group)")
            out["shield_spans_subgroup"] = bool(self.spans_subgroups[group])
        out["shield_backtracks"] = int(self.backtracks)
        out["shield_num_edges"] = len(self.edges)
        out["shield_num_broken_edges"] = len(self.broken_edges)
        out["shield_solver_failures"] = int(self.solver_failures)
        return out

    def robot_info_arrays(self, groups: np.ndarray) -> dict[str, np.ndarray]:
        """:data:`INFO_KEYS` as arrays (N,) (float64, or bool for the flags): what
        :meth:`robot_infos` gives per robot, for array consumers (a batched env)."""
        n = len(groups)

        def full(v):
            return np.full(n, v)

        return {"shield_status": full(self.status_code),
                "shield_intervened": full(bool(self.intervened)),
                "shield_corrected": self.corrected.astype(bool),
                "shield_fallback": full(self.fallback), "shield_unsafe": full(self.unsafe),
                "shield_deviation": self.deviation_per_robot.astype(float),
                "shield_spans_team": full(bool(self.spans_team)),
                "shield_spans_subgroup": np.asarray(self.spans_subgroups, dtype=bool)[groups],
                "shield_backtracks": full(int(self.backtracks)),
                "shield_num_edges": full(len(self.edges)),
                "shield_num_broken_edges": full(len(self.broken_edges)),
                "shield_solver_failures": full(int(self.solver_failures))}

    def info_template(self) -> dict:
        """The team's :data:`INFO_KEYS` figures in their order, the three per-robot ones
        (``shield_corrected``, ``shield_deviation``, ``shield_spans_subgroup``) as None: a
        caller updates each robot's info with it and then sets those three (the keys keep
        this order), cheaper per robot than :meth:`robot_infos`' dicts."""
        return {"shield_status": self.status_code, "shield_intervened": bool(self.intervened),
                "shield_corrected": None, "shield_fallback": self.fallback,
                "shield_unsafe": self.unsafe, "shield_deviation": None,
                "shield_spans_team": bool(self.spans_team), "shield_spans_subgroup": None,
                "shield_backtracks": int(self.backtracks), "shield_num_edges": len(self.edges),
                "shield_num_broken_edges": len(self.broken_edges),
                "shield_solver_failures": int(self.solver_failures)}

    def robot_infos(self, groups: np.ndarray) -> list[dict]:
        """``[info(i, groups[i]) for every robot i]``, the team's figures computed once."""
        status, intervened = self.status_code, bool(self.intervened)
        fallback, unsafe, spans = self.fallback, self.unsafe, bool(self.spans_team)
        back, n_e, n_b = int(self.backtracks), len(self.edges), len(self.broken_edges)
        fails = int(self.solver_failures)
        sub = self.spans_subgroups.tolist()
        return [{"shield_status": status, "shield_intervened": intervened,
                 "shield_corrected": c, "shield_fallback": fallback, "shield_unsafe": unsafe,
                 "shield_deviation": d, "shield_spans_team": spans,
                 "shield_spans_subgroup": sub[g], "shield_backtracks": back,
                 "shield_num_edges": n_e, "shield_num_broken_edges": n_b,
                 "shield_solver_failures": fails}
                for d, c, g in zip(self.deviation_per_robot.tolist(), self.corrected.tolist(),
                                   groups.tolist(), strict=True)]


def make_report(method: str, status: str, u: np.ndarray, u_hat: np.ndarray, tree: np.ndarray,
                broken: np.ndarray, groups: np.ndarray, speed: SpeedSet, t0: float,
                **counts) -> ShieldReport:
    """The report of one call (``counts``: rows_total, rows_kept, row_counts, num_candidates,
    num_penalised, backtracks, message, solver_failures, and ``unsafe``: the call state's
    :class:`~mlccst_env.shield.verify.StateCheck`)."""
    # deviation per robot; intervened: changed beyond what the speed limit alone does to u_hat;
    # a tree (forest) is acyclic, so its induced subgraph on a subgroup of n_m robots spans
    # that subgroup exactly when it has n_m - 1 edges (one compiled pass)
    sizes = counts.get("sizes")
    if sizes is None:
        sizes = np.bincount(groups, minlength=int(groups.max()) + 1)
    box, verts, normals, offset = speed._kernel_args
    dev, mean, change, spans_sub = K.report_figures(u, u_hat, tree, groups, sizes, box, verts,
                                                    normals, offset)
    corrected = (change > CORRECTED_TOL) & (status != "unfiltered")
    unsafe = counts.get("unsafe")
    extra = {} if unsafe is None or not unsafe.unsafe else {
        "unsafe_pairs": unsafe.pairs.copy(), "unsafe_obstacle": unsafe.obstacle_robots,
        "unsafe_wall": unsafe.wall_robots}
    return ShieldReport(
        method=method, status=status, edges=tree.copy(), broken_edges=broken.copy(),
        rows_total=int(counts.get("rows_total", 0)), rows_kept=int(counts.get("rows_kept", 0)),
        row_counts=dict(counts.get("row_counts", {})),
        deviation=mean, deviation_per_robot=dev,
        intervened=bool(corrected.any()), corrected=corrected,
        spans_team=bool(len(tree) == len(u) - 1), spans_subgroups=spans_sub,
        num_candidates=int(counts.get("num_candidates", 0)),
        num_penalised=int(counts.get("num_penalised", 0)),
        backtracks=int(counts.get("backtracks", 0)), message=str(counts.get("message", "")),
        solver_failures=int(counts.get("solver_failures", 0)),
        time_total=time.perf_counter() - t0, **extra,
    )
