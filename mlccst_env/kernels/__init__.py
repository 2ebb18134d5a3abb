"""Compiled (numba, nopython) kernels for the filter's hot geometry and row building.

README
======

Every kernel is ``@njit(cache=True, nogil=True, error_model="numpy")`` without fastmath and
reproduces a numpy oracle of the package (booleans bit-for-bit, floats to the last bit or
1e-12; ``tests/test_kernels.py`` compares them on random and degenerate inputs). One call does
one pass over the data, so at small N the call count, not the arithmetic, is what costs.

Modules (one job each):

- ``geometry``: ``segments_occluded``, ``segment_clearance``, ``point_distance``,
  ``contains`` (oracle ``geometry.Obstacles``), on the packed tuple of
  :func:`prepare_obstacles`;
- ``pairs``: ``pairs_within`` (``graph.range_edges``), ``points_near`` (cKDTree
  ``sparse_distance_matrix`` against the boundary samples);
- ``candidates``: ``candidate_graph`` (oracle: ``tests/oracles.py``'s
  ``LegacyFilter._candidates``: range pairs, exact occlusion, clearance, thickness, penalty in
  one call), ``candidate_edges``, ``edge_thickness`` (``LegacyFilter._thickness`` for given
  edges);
- ``rows``: ``barrier_rows`` (oracles: the per-kind row builders of ``tests/oracles.py``,
  ``safety_rows`` ... ``los_rows``, with their pruning radii);
- ``tree``: ``tree_weights``, ``spanning_tree`` (the subgroup-first Kruskal; oracles
  ``connectivity_weights``, ``los_weights``, ``spanning_tree``: scipy's MST on the ranks);
- ``qp``: ``speed_nearest``, ``speed_project``, ``speed_excess``, ``screen_rows``, ``qp_check``,
  ``row_components``, ``los_margins``,
  ``dense_problem`` (the QP layer's projections, residuals and daqp working-set assembly);
- ``dense_qp``: ``projection_qp`` (the working-set QP itself, a dual active set on sparse
  rows; oracles daqp and clarabel);
- ``team``: ``team_figures`` (the env's LOS graph, connectivity, lambda_2 and distances),
  ``team_step`` (everything the env reads after a step, in one call; lambda_2 kept while the
  graph's edges stay, in a ``lambda_cache``), ``clip_saturate``;
- ``nearest``: ``observations`` (k nearest robots and boundary samples);
- ``waypoints``: ``waypoints`` (the roadmap's next waypoint of every robot), ``cost_to_go``
  (the roadmap's path length from every node to every target), ``new_target_waypoints``
  (waypoints toward targets without a table: the cost-to-go of only the robots that need it);
- ``starts``: ``greedy_accept`` (the start sampler's candidate acceptance);
- ``slots``: ``configuration_scores`` (how far candidate task configurations are from LOS
  connected: ``world.tasks``' holdable slot layout);
- ``verify``: ``violations`` (``_violations``), ``verify_step`` (``_verify``'s halving loop);
- ``distances``: ``task_distances`` (``metrics.task_distances``), ``region_distances``
  (``world.success.region_distances``);
- ``escape``: ``relax_angles``, ``chain_parents`` (the escape controller's slot
  relaxation and chain search; oracles its numpy loop and scipy's breadth-first order);
- ``unicycle``: ``heading_dirs``, ``body_centers``, ``controlled_points``,
  ``unicycle_velocities``, ``unicycle_step``, ``body_velocity``, ``unicycle_rows`` (the one
  definition of the unicycle figures: ``world.dynamics.Unicycle`` and the filter call them;
  oracles the numpy formulas of ``world.dynamics`` and ``shield.barriers``);
- ``daqp_bridge``: ``daqp_solve`` (``daqp.solve``'s own C function, called from compiled code;
  oracle ``daqp.solve`` bit for bit, checked at first use by ``bridge_ready``);
- ``fused_filter``: ``filter_fast``, ``filter_batch`` (the filter's common case in one call,
  of one state or of B copies; oracle: ``MLCCSTFilter`` with ``fast_path = None``, bit for
  bit, ``tests/test_fused_filter.py``);
- ``nominal``: ``nominal_batch`` (the batched env's nominal controllers: the escape
  controller's plan and command and the progress clock of B copies; oracle: each copy's own
  ``agents.EscapePolicy`` / ``TaskPolicy`` and env, ``tests/test_batch_nominal.py``),
  ``chain_targets`` (an escape chain's targets, which ``EscapePolicy`` calls too; oracle:
  ``tests/oracles.py``' numpy form).

Precompute once per obstacle set / filter: ``obs = prepare_obstacles(obstacles)``,
``sgrid = sample_grid(samples)``, ``rp = row_params(...)``, ``box, verts = speed_args(speed)``,
``vp = verify_params(...)``. These are plain tuples / arrays (a namedtuple argument costs
~0.7 us more per call). Per call: a tuple argument costs ~0.45 us of dispatch, every returned
array ~0.35 us (``barrier_rows`` returns eight).

Inputs must be C-contiguous, writable float64 (points ``(n, 2)``, per-edge ``(E,)``) and int64
(edges ``(E, 2)``): numba compiles one specialisation per argument type, so a float32,
Fortran-ordered, sliced or read-only array (``Obstacles`` arrays and ``Scenario.workspace`` are
read-only; the packers copy them) silently triggers a fresh compile (seconds), not an error.
Kernels hold no state and release the GIL, so they are thread-safe.

Cold JIT (``benchmarks/bench_kernels.py --jit-only --baseline REF``): every kernel is
compiled once per machine into numba's on-disk cache and loaded from it afterwards (all of
them in ~1 s). ``python -m mlccst_env.kernels`` (module ``warmup``: the list ``ENTRIES``, one
entry per kernel) compiles everything, in parallel processes when the cache is cold, with a
progress bar; ``make`` runs it at install time so ``make demo`` never compiles. Without it,
the first kernel call of a process that has to compile logs one line first (``_notice``: the
``mlccst_env.kernels`` logger, WARNING, stderr unless logging is configured): what compiles,
about how long, where it is cached. Measured (2-core shared machine under load 13-14, two
interleaved rounds, an empty cache each): every kernel in one process 37 s CPU, before the
changes below 51 s (paired 0.68x and 0.78x; wall 0.57x), 44 s with the fused filter kernels
(``filter_fast``, ``filter_batch``, which link the others); ``spanning_tree`` 4x less, the env's
team kernels 1.6x less. Two warm-up processes side by side cost 5-16 % more CPU in all (each
compiles the shared helpers again) and gained no wall time on those busy cores, so the
command starts as many as there are idle cores.

Compile time is mostly numba typing and LLVM per specialisation, so: one signature per kernel
(numba compiles one specialisation per argument type: a float32, Fortran-ordered, sliced or
read-only array, or a *literal* constant passed from compiled code, ``f(x, True)`` or
``g(-1)``, compiles a second one; pass ``np.bool_(True)`` / ``np.int64(-1)``; the warm-up
command warns about any kernel it saw compiled twice); no numba-IR inlining (``inline=``);
helpers without Python / C wrappers and not cached (``_grid``); no generic numpy routines
whose numba implementation is large for what they do here (``np.argsort`` compiled a
generic sort per dtype, ~3 s: ``tree._stable_argsort``).

The cache lives in ``mlccst_env/kernels/__pycache__`` (or under ``NUMBA_CACHE_DIR``); parallel
processes (pytest-xdist) may compile concurrently, numba writes cache files atomically. Numba
keys a cached function on its own source file only, so a kernel that inlined an edited helper
of another module would load stale: importing this package compares a hash of all its sources
with a stamp in the cache directory and clears the directory's ``.nbi`` / ``.nbc`` files when
they differ (``_cache``).
"""

from .. import _llvm_hooks
from . import _notice, env_step, nominal
from ._cache import invalidate_stale
from ._grid import sample_grid
from .candidates import candidate_edges, candidate_graph, edge_thickness
from .daqp_bridge import bridge_ready as daqp_bridge_ready
from .daqp_bridge import daqp_settings, daqp_solve
from .dense_qp import OPTIMAL as QP_OPTIMAL
from .dense_qp import projection_qp
from .distances import region_distances, task_distances
from .env_step import env_batch
from .escape import chain_parents, relax_angles
from .fused_filter import FIXED as FUSED_FIXED
from .fused_filter import MCCST as FUSED_MCCST
from .fused_filter import MLCCST as FUSED_MLCCST
from .fused_filter import SLOW_REASONS, filter_batch, filter_fast
from .fused_filter import SOLVER_COMPILED as FUSED_SOLVER_COMPILED
from .fused_filter import SOLVER_DAQP as FUSED_SOLVER_DAQP
from .geometry import (
    OBSTACLE_FIELDS,
    contains,
    point_distance,
    prepare_obstacles,
    segment_clearance,
    segments_occluded,
    signed_distance,
)
from .nearest import observations
from .nominal import chain_targets, nominal_batch
from .pairs import pairs_within, points_near
from .qp import (
    dense_problem,
    facet_update,
    los_margins,
    qp_check,
    report_figures,
    row_components,
    screen_rows,
    speed_excess,
    speed_nearest,
    speed_project,
)
from .rows import ROW_PARAMS, barrier_rows, row_params, speed_args
from .slots import configuration_scores
from .starts import greedy_accept
from .task_law import task_command
from .team import clip_saturate, lambda_cache, team_figures, team_step
from .tree import spanning_tree, tree_weights
from .unicycle import (
    body_centers,
    body_velocity,
    controlled_points,
    heading_dirs,
    unicycle_rows,
    unicycle_step,
    unicycle_velocities,
)
from .verify import VERIFY_PARAMS, verify_params, verify_step, violations
from .waypoints import cost_to_go, new_target_waypoints, waypoints

invalidate_stale(segments_occluded)  # before any kernel loads from the on-disk cache
_notice.install()  # one line before the first cold compile of a process
_llvm_hooks.guard_compiles()  # Ctrl-C while a kernel loads: a KeyboardInterrupt, not a crash

__all__ = [
    "FUSED_FIXED",
    "FUSED_MCCST",
    "FUSED_MLCCST",
    "FUSED_SOLVER_COMPILED",
    "FUSED_SOLVER_DAQP",
    "OBSTACLE_FIELDS",
    "SLOW_REASONS",
    "QP_OPTIMAL",
    "ROW_PARAMS",
    "VERIFY_PARAMS",
    "barrier_rows",
    "body_centers",
    "body_velocity",
    "candidate_edges",
    "clip_saturate",
    "configuration_scores",
    "daqp_bridge_ready",
    "daqp_settings",
    "daqp_solve",
    "candidate_graph",
    "chain_parents",
    "chain_targets",
    "contains",
    "controlled_points",
    "cost_to_go",
    "dense_problem",
    "edge_thickness",
    "env_batch",
    "env_step",
    "facet_update",
    "filter_batch",
    "filter_fast",
    "greedy_accept",
    "heading_dirs",
    "lambda_cache",
    "los_margins",
    "new_target_waypoints",
    "nominal",
    "nominal_batch",
    "observations",
    "pairs_within",
    "point_distance",
    "points_near",
    "prepare_obstacles",
    "projection_qp",
    "qp_check",
    "region_distances",
    "relax_angles",
    "report_figures",
    "row_components",
    "row_params",
    "sample_grid",
    "screen_rows",
    "segment_clearance",
    "segments_occluded",
    "signed_distance",
    "spanning_tree",
    "task_command",
    "task_distances",
    "speed_args",
    "speed_excess",
    "speed_nearest",
    "speed_project",
    "team_figures",
    "team_step",
    "tree_weights",
    "unicycle_rows",
    "unicycle_step",
    "unicycle_velocities",
    "verify_params",
    "verify_step",
    "violations",
    "waypoints",
]
