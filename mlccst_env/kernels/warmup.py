"""Compile (or load from the on-disk cache) every kernel once, with the argument types the
filter uses: float64 C-contiguous points, int64 edges, Python / numpy scalars.

``python -m mlccst_env.kernels`` runs it and prints the seconds per kernel; run it once after
installing (e.g. in the Makefile's install step) so the first filter call of ``make demo``
loads cached machine code instead of compiling (see the package README).
"""

from __future__ import annotations

import time

import numpy as np

from ..geometry import Obstacles, box
from ._grid import sample_grid
from .candidates import candidate_edges, candidate_graph, edge_thickness
from .daqp_bridge import daqp_settings, daqp_solve
from .dense_qp import projection_qp
from .distances import task_distances
from .geometry import (
    contains,
    point_distance,
    prepare_obstacles,
    segment_clearance,
    segments_occluded,
    signed_distance,
)
from .nearest import observations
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
from .rows import barrier_rows, row_params
from .slots import configuration_scores
from .starts import greedy_accept
from .team import clip_saturate, team_figures, team_step
from .tree import spanning_tree, tree_weights
from .verify import verify_params, verify_step, violations
from .waypoints import waypoints

FILTER_KERNELS = ("candidate_graph", "barrier_rows", "verify_step")


def warmup(which: str = "all") -> dict[str, float]:
    """Seconds (wall) of the first call of each kernel in this process: ``"filter"`` the
    three kernels of one filter call (:data:`FILTER_KERNELS`), ``"all"`` every kernel, then
    (``"rollout"``) a few filtered env steps of every method, both dynamics and both speed
    sets, so every argument type the package passes is compiled too."""
    obstacles = Obstacles.from_polygons([box((0.4, 0.4), (0.6, 0.6))])
    obs = prepare_obstacles(obstacles)
    samples = obstacles.sample_boundary(0.05)
    sgrid = sample_grid(samples)
    x = np.array([[0.1, 0.1], [0.3, 0.1], [0.1, 0.3], [0.9, 0.9]])
    edges = np.array([[0, 1], [0, 2]], dtype=np.int64)
    d = np.full(len(edges), 0.05)
    ws = np.array([[0.0, 0.0], [1.0, 1.0]])
    rp = row_params(0.04, 0.041, 0.5, 10.0, 0.2, 0.005, 0.02, ws)
    vp = verify_params(0.04, 0.04, 0.02, 0.5, 1e-9, ws)
    verts = np.array([[0.2, 0.0], [0.0, 0.2], [-0.2, 0.0], [0.0, -0.2]])
    calls = {
        "candidate_graph": lambda: candidate_graph(x, 0.5, obs, sgrid, True, 0.0556, 0.9, 0.0125,
                                                   0.05),
        "barrier_rows": lambda: barrier_rows(x, edges, d, d, sgrid, rp, 0.0, verts, True, True,
                                             False, True),
        "verify_step": lambda: verify_step(x, np.zeros_like(x), edges, obs, vp, True, True, 0.033,
                                           4),
        "edge_thickness": lambda: edge_thickness(x, edges, obs, sgrid, 0.0556, 0.9, 0.0125, 0.05,
                                                 True),
        "violations": lambda: violations(x, edges, obs, vp, True, True),
        "candidate_edges": lambda: candidate_edges(x, 0.5, obs, True),
        "segments_occluded": lambda: segments_occluded(x, x[::-1].copy(), obs),
        "segment_clearance": lambda: segment_clearance(x, x[::-1].copy(), obs, 0.1, True),
        "point_distance": lambda: point_distance(x, obs, 0.04),
        "signed_distance": lambda: signed_distance(x, obs, 0.04),
        "contains": lambda: contains(x, obs),
        "pairs_within": lambda: pairs_within(x, 0.5),
        "points_near": lambda: points_near(x, sgrid, 0.1),
        "tree_weights": lambda: tree_weights(x, x, edges, d, 0.5, 10.0, x[0], np.eye(2), True),
        "spanning_tree": lambda: spanning_tree(4, edges, np.zeros(4, dtype=np.int64), d,
                                               np.zeros(2, dtype=np.bool_)),
        "speed_nearest": lambda: speed_nearest(x, 0.0, verts, verts, 0.1),
        "speed_project": lambda: speed_project(x, 0.0, verts, 0.1),
        "screen_rows": lambda: screen_rows(edges[:, 0].copy(), x[:2].copy(),
                                           edges[:, 1].copy(), x[:2].copy(), d, x, 0.02),
        "qp_check": lambda: qp_check(edges[:, 0].copy(), x[:2].copy(), edges[:, 1].copy(),
                                     x[:2].copy(), d, x, np.zeros(2, dtype=np.bool_), 1e-7,
                                     0.0, verts, 0.1),
        "speed_excess": lambda: speed_excess(x, 0.0, verts, 0.1),
        "los_margins": lambda: los_margins(d, 0.5, 0.01, 1.0),
        "row_components": lambda: row_components(edges[:, 0].copy(), edges[:, 1].copy(),
                                                 np.ones(2, dtype=np.bool_), 4, 16),
        "dense_problem": lambda: dense_problem(
            edges[:, 0].copy(), x[:2].copy(), edges[:, 1].copy(), x[:2].copy(), d,
            np.ones(2, dtype=np.bool_), np.arange(4), 4, edges[:, 0].copy(),
            edges[:, 1].copy(), verts, 0.1, 0.2, 1e-7),
        "projection_qp": lambda: projection_qp(-x[0].copy(), np.ones((1, 2)),
                                               np.array([1.0, 1.0, 0.5]),
                                               np.array([-1.0, -1.0, -1e30]), 1e-12, 50),
        "report_figures": lambda: report_figures(x, x, edges, np.zeros(4, dtype=np.int64),
                                                 np.array([4]), 0.0, verts, verts, 0.1),
        "greedy_accept": lambda: greedy_accept(x, x[:1].copy(), 2, 0.08),
        "configuration_scores": lambda: configuration_scores(
            x, np.arange(2), np.stack([x[:2], x[2:]]), np.zeros(4, dtype=np.int64), 1, obs,
            0.5),
        "team_step": lambda: team_step(x, x, x[::-1].copy(), np.zeros(4, dtype=np.int64), 1,
                                       obs, 0.5, np.zeros(4, dtype=np.int64), verts,
                                       np.zeros((4, 1)), 0.05, sgrid, 6, 4),
        "clip_saturate": lambda: clip_saturate(x, 1.0, 0.2, 0.2),
        "team_figures": lambda: team_figures(x, np.zeros(4, dtype=np.int64), 1, obs, 0.5, True),
        "observations": lambda: observations(x, np.zeros(4, dtype=np.int64), 1, x, x, edges,
                                             sgrid, 6, 4),
        "waypoints": lambda: waypoints(x, x[::-1].copy(), np.zeros(4, dtype=np.int64), verts,
                                       np.zeros((4, 1)), obs, 0.05),
        "facet_update": lambda: facet_update(x, edges[:, 0].copy(), edges[:, 1].copy(), verts,
                                             0.1, 1, False),
        "daqp_solve": lambda: daqp_solve(np.eye(2), -x[0].copy(), np.ones((1, 2)),
                                         np.array([1.0, 1.0, 0.5]),
                                         np.array([-1.0, -1.0, -1e30]), daqp_settings()),
        "filter_fast": lambda: _filter_call(obstacles, x),
        "task_distances": lambda: task_distances(x, np.zeros(4, dtype=np.int64), x[:1].copy(),
                                                 np.zeros(1)),
    }
    names = FILTER_KERNELS if which == "filter" else tuple(calls)
    out = {}
    for name in names:
        t0 = time.perf_counter()
        calls[name]()
        out[name] = time.perf_counter() - t0
    if which in ("all", "rollout"):
        t0 = time.perf_counter()
        _rollouts()
        out["rollout"] = time.perf_counter() - t0
    return out


def _filter_call(obstacles: Obstacles, x: np.ndarray) -> None:
    """One call of a filter's compiled fast path (:func:`.fused_filter.filter_fast`)."""
    from ..shield import MLCCSTFilter

    filt = MLCCSTFilter(obstacles, np.zeros(len(x), dtype=np.int64), method="mlccst")
    filt(x, np.full_like(x, 0.05))


def _rollouts() -> None:
    """A few filtered steps of every method x dynamics x speed set on the built-in scenario
    (the package's own calls, so every specialisation it uses is in the cache)."""
    from ..experiments import RolloutConfig, run_rollout

    for dynamics in ("single_integrator", "unicycle"):
        for method in ("mlccst", "mccst", "fixed"):
            for speed_limit in ("polygon", "box"):
                config = RolloutConfig(num_robots=8, method=method, dynamics=dynamics, steps=3,
                                       params={"speed_limit": speed_limit})
                run_rollout(config, progress=False)
