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
from .geometry import (
    contains,
    point_distance,
    prepare_obstacles,
    segment_clearance,
    segments_occluded,
    signed_distance,
)
from .pairs import pairs_within, points_near
from .rows import barrier_rows, row_params
from .verify import verify_params, verify_step, violations

FILTER_KERNELS = ("candidate_graph", "barrier_rows", "verify_step")


def warmup(which: str = "all") -> dict[str, float]:
    """Seconds (wall) of the first call of each kernel in this process: ``"filter"`` the
    three kernels of one filter call (:data:`FILTER_KERNELS`), ``"all"`` every kernel."""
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
    }
    names = FILTER_KERNELS if which == "filter" else tuple(calls)
    out = {}
    for name in names:
        t0 = time.perf_counter()
        calls[name]()
        out[name] = time.perf_counter() - t0
    return out
