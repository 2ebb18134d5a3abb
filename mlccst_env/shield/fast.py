"""The filter's compiled fast path: :class:`FastPath`, what ``MLCCSTFilter`` tries first.

One call of :func:`mlccst_env.kernels.filter_fast` runs every stage of the common case (a
safe state, the working-set QPs solved by daqp, the step verified within its backtracks, no
re-plan) and returns the report's figures; this module packs the filter's constants for it
once, turns its outputs into a :class:`~.report.ShieldReport` and keeps the filter's state
(the ``fixed`` tree, the warm start) as the Python path does. When the kernel says the call
left the common case, :meth:`FastPath.run` returns None and the filter runs its Python stages
from the start, so the recovery tiers are reached exactly as before and every answer is the
Python path's bit for bit (``tests/test_fused_filter.py``).

The fast path exists for single-integrator and unicycle bodies (``unicycle_rows`` ``"body"`` or
``"body_direct"``: the body map, the sliding target and the check of the bodies' motion are
compiled too) with ``prune`` and ``verify`` on and the solvers ``"auto"``, ``"daqp"`` and
``"compiled"``; other configurations (``unicycle_rows="inflate"``, whose point rows stay in
Python; a qpsolvers backend by name) always take the Python path. :attr:`FastPath.slow_calls`
counts, per reason (``kernels.SLOW_REASONS``), the calls that went to the Python path.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import qpsolvers

from .. import kernels as K
from ..geometry import as_points
from .barriers import KIND_NAMES
from .qp.active_set import BATCH_ROBOTS, COMPILED_MAX_VARS, COMPILED_TOL, SCREEN
from .qp.assembly import FEASIBILITY_TOL, ROW_TIGHTENING
from .qp.backends import AUTO_DENSE_MAX_VARS, COMPILED
from .report import CORRECTED_TOL, STATUSES, ShieldReport
from .rows import los_margin_args


class _Filter(Protocol):
    """What the fast path reads and keeps of its :class:`~.filter.MLCCSTFilter` (a protocol,
    so this module does not import the filter, which imports it)."""

    method: str
    params: Any
    setup: Any
    limits: Any
    groups: np.ndarray
    _sizes: np.ndarray
    _fixed_tree: np.ndarray | None
    _last_u: np.ndarray | None

__all__ = ["FastPath"]

_METHODS = {"mlccst": K.FUSED_MLCCST, "fixed": K.FUSED_FIXED, "mccst": K.FUSED_MCCST}
_NO_EDGES = np.zeros((0, 2), dtype=np.int64)  # writable: a read-only one compiles apart
_NO_DIRS = np.zeros((0, 2))  # single integrators: the bodies are the points
#: the report's "already unsafe" figures of a safe state (the fast path's states are safe):
#: shared, read-only
_NO_PAIRS = np.zeros((0, 2), dtype=np.int64)
_NO_ROBOTS = np.zeros(0, dtype=np.int64)
_NO_PAIRS.flags.writeable = _NO_ROBOTS.flags.writeable = False
_NO_LIMIT = np.iinfo(np.int64).max // 4


@dataclass
class FastPath:
    """The packed constants of one filter for :func:`mlccst_env.kernels.filter_fast`.

    :ivar args: the kernel's arguments after ``fixed_state`` (obstacles ... daqp settings).
    :ivar slow_calls: calls handed to the Python path, by reason.
    """

    args: tuple
    slow_calls: dict[str, int] = field(default_factory=dict)

    @classmethod
    def build(cls, filt: _Filter) -> FastPath | None:
        """The fast path of ``filt``, or None where its configuration has none (module
        docstring)."""
        p, setup, lim = filt.params, filt.setup, filt.limits
        if (filt.method not in _METHODS or setup.inflate or not p.prune or not p.verify
                or p.solver not in ("auto", "daqp", COMPILED)):
            return None
        box, verts, normals, offset = setup.speed._kernel_args
        fp = np.array([
            lim.r_comm, p.delta / p.clearance_fraction, p.clearance_fraction,
            setup.delta_floor, p.delta, p.gamma, *los_margin_args(setup), box, offset,
            setup.speed.u_max, ROW_TIGHTENING, FEASIBILITY_TOL, SCREEN, lim.dt, CORRECTED_TOL,
            COMPILED_TOL], dtype=np.float64)
        if p.solver == "daqp" or "clarabel" not in qpsolvers.available_solvers:
            max_daqp = _NO_LIMIT  # resolve_solver: daqp at any size
        else:
            max_daqp = AUTO_DENSE_MAX_VARS
        ip = np.array([
            _METHODS[filt.method], setup.uses_los, setup.has_samples, setup.inner is not None,
            p.los_derivative == "exact", p.prune,
            K.FUSED_SOLVER_COMPILED if p.solver == COMPILED else K.FUSED_SOLVER_DAQP,
            max_daqp, COMPILED_MAX_VARS, BATCH_ROBOTS, p.max_backtracks, setup.speed.sides,
            K.daqp_bridge_ready(), len(KIND_NAMES),
            setup.unicycle and p.unicycle_rows == "body"], dtype=np.int64)
        args = (setup.kernel_obstacles, setup.kernel_samples, fp, ip, setup.kernel_rows,
                verts, normals, setup.kernel_verify,
                np.ascontiguousarray(setup.sample_mean, dtype=np.float64),
                np.ascontiguousarray(setup.sample_cov, dtype=np.float64), K.daqp_settings())
        return cls(args)

    def run(self, filt: _Filter, bodies: np.ndarray, dirs: np.ndarray | None,
            u_hat: np.ndarray, t0: float) -> tuple[np.ndarray, ShieldReport] | None:
        """``(u, report)`` of one call at ``bodies`` (N, 2) (the points for single
        integrators) with, for unicycles, their unit headings ``dirs`` (N, 2), and the nominal
        ``u_hat`` (N, 2) (C-contiguous float64, the right shapes), or None when the call needs
        the Python path (then nothing of the filter's state changed). A non-finite entry
        raises :class:`~mlccst_env.errors.InputError` naming it."""
        stored = filt.method == "fixed" and filt._fixed_tree is not None
        tree_in = filt._fixed_tree if stored else _NO_EDGES
        out = K.filter_fast(bodies, u_hat, _NO_DIRS if dirs is None else dirs, filt.groups,
                            filt._sizes, tree_in, int(stored), *self.args)
        code = int(out[0])
        if code == K.fused_filter.NON_FINITE:  # name the entry (the caller left the check)
            as_points(bodies, "x")
            as_points(u_hat, "u_hat")
        if code:
            reason = K.SLOW_REASONS[code]
            self.slow_calls[reason] = self.slow_calls.get(reason, 0) + 1
            return None
        (_, u, status, backtracks, tree, broken, total, kept, counts, candidates, penalised,
         dev, mean, corrected, spans) = out
        t1 = time.perf_counter()
        if filt.method == "fixed" and not stored:
            filt._fixed_tree = tree
        if stored:
            tree = tree.copy()  # the kernel hands the stored tree back
        filt._last_u = u.ravel().copy()
        rep = ShieldReport(
            method=filt.method, status=STATUSES[status], edges=tree, broken_edges=broken,
            rows_total=int(total), rows_kept=int(kept),
            row_counts=dict(zip(KIND_NAMES, counts.tolist(), strict=True)),
            deviation=mean, deviation_per_robot=dev,
            intervened=bool(np.count_nonzero(corrected)), corrected=corrected,
            spans_team=bool(len(tree) == len(u) - 1), spans_subgroups=spans,
            num_candidates=int(candidates), num_penalised=int(penalised),
            backtracks=int(backtracks), time_qp=t1 - t0, unsafe_pairs=_NO_PAIRS,
            unsafe_obstacle=_NO_ROBOTS, unsafe_wall=_NO_ROBOTS)
        rep.time_total = time.perf_counter() - t0
        return u, rep
