"""The filter's quadratic program (stage 4).

- :mod:`.backends` - one QP through one backend (qpsolvers, proxsuite), a result, never raises;
- :mod:`.assembly` - rows to qpsolvers' ``G, h``, speed facets, the feasibility tolerances;
- :mod:`.active_set` - the exact working-set projection (:func:`solve_active_set`) and the
  facet active set for the polygon speed limit (:func:`solve_projection`);
- :mod:`.relaxed` - the fallback with slack on the connectivity rows (:func:`solve_relaxed`);
- :mod:`.results` - :class:`QPSolution`, :class:`QPResult`.
"""

from .active_set import solve_active_set, solve_projection
from .assembly import FEASIBILITY_TOL, ROW_TIGHTENING
from .backends import AUTO_DENSE_MAX_VARS, check_solver, resolve_solver, solve_qp
from .relaxed import solve_relaxed
from .results import QPResult, QPSolution

__all__ = ["AUTO_DENSE_MAX_VARS", "FEASIBILITY_TOL", "QPResult", "QPSolution",
           "ROW_TIGHTENING", "check_solver", "resolve_solver", "solve_active_set",
           "solve_projection", "solve_qp", "solve_relaxed"]
