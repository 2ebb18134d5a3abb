"""Result objects of the QP layer: :class:`QPSolution` (one backend call) and
:class:`QPResult` (the filter's projection, in robot velocities)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FAILED", "INFEASIBLE", "SOLVED", "QPResult", "QPSolution"]

SOLVED, INFEASIBLE, FAILED = "solved", "infeasible", "failed"


@dataclass(frozen=True)
class QPSolution:
    """One backend call: ``x`` (n,) or None, ``status`` (``"solved"``, ``"infeasible"``,
    ``"failed"``), a one-line ``message`` when not solved, and the solver's own time (s)."""

    x: np.ndarray | None
    status: str
    message: str = ""
    solve_time: float = 0.0

    @property
    def found(self) -> bool:
        return self.status == SOLVED


@dataclass(frozen=True)
class QPResult:
    """The filter's QP: ``u`` (N, 2) or None, ``found`` (u satisfies every row and the speed
    set to FEASIBILITY_TOL), the largest violation, the solvers' summed time (s), a
    ``message`` saying why nothing was found, and ``solver_failed``: no answer because the
    backend failed (raised, returned nothing usable, stopped without a verdict), not because
    it proved the problem infeasible."""

    u: np.ndarray | None
    found: bool
    max_violation: float
    solve_time: float = 0.0
    message: str = ""
    solver_failed: bool = False

    @staticmethod
    def failed(message: str, solve_time: float = 0.0, status: str = INFEASIBLE) -> QPResult:
        """No solution; ``status`` is the backend's (:data:`FAILED`: the solver's fault)."""
        return QPResult(None, False, np.inf, solve_time, message, status == FAILED)
