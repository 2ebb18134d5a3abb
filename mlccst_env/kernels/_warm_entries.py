"""The warm-up's table: one :class:`Entry` per kernel (its call on the shared
:class:`Fixture` with the package's argument types, and its cold compile seconds), in
compile order; :mod:`.warmup` runs it (the module docstring there says how to add one).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import kernels as K
from ..geometry import Obstacles, box
from . import _warm_calls as W
from . import unicycle as U

__all__ = ["ENTRIES", "Entry", "Fixture", "fixture"]


@dataclass(frozen=True)
class Fixture:
    """Small inputs of every kernel (one obstacle, four robots), built once per process."""

    obstacles: Obstacles
    obs: tuple
    sgrid: tuple
    x: np.ndarray
    edges: np.ndarray
    d: np.ndarray
    rp: np.ndarray
    vp: np.ndarray
    verts: np.ndarray


@functools.lru_cache(maxsize=1)
def fixture() -> Fixture:
    obstacles = Obstacles.from_polygons([box((0.4, 0.4), (0.6, 0.6))])
    ws = np.array([[0.0, 0.0], [1.0, 1.0]])
    edges = np.array([[0, 1], [0, 2]], dtype=np.int64)
    return Fixture(
        obstacles=obstacles,
        obs=K.prepare_obstacles(obstacles),
        sgrid=K.sample_grid(obstacles.sample_boundary(0.05)),
        x=np.array([[0.1, 0.1], [0.3, 0.1], [0.1, 0.3], [0.9, 0.9]]),
        edges=edges,
        d=np.full(len(edges), 0.05),
        rp=K.row_params(0.04, 0.041, 0.5, 10.0, 0.2, 0.005, 0.02, ws),
        vp=K.verify_params(0.04, 0.04, 0.02, 0.5, 1e-9, ws),
        verts=np.array([[0.2, 0.0], [0.0, 0.2], [-0.2, 0.0], [0.0, -0.2]]),
    )


@dataclass(frozen=True)
class Entry:
    """One kernel of the warm-up: ``call(fixture())`` compiles (or loads) ``kernel``.

    ``seconds``: its cold compile in one process of the 2-core development machine, CPU
    seconds (= wall on an idle core; ``benchmarks/bench_kernels.py``'s per-kernel column
    scaled by its CPU / wall; helpers it shares with kernels listed before it are counted
    there). ``group``: entries of one group compile in one
    process, in list order (e.g. a kernel with the kernels it calls); default: its name.
    ``after``: entries whose processes must have finished first, so that this one links
    their cached machine code instead of compiling them again (a kernel calling many
    others)."""

    name: str
    kernel: Any
    call: Callable[[Fixture], object]
    seconds: float
    group: str = ""
    after: tuple[str, ...] = ()


def _i(n: int) -> np.ndarray:
    return np.zeros(n, dtype=np.int64)


def _col(f: Fixture, c: int) -> np.ndarray:
    return f.edges[:, c].copy()


#: the kernels the fused filter calls: cached first, its process links them
_FUSED_CALLS = ("candidate_graph", "edge_thickness", "barrier_rows", "verify_step", "violations",
                "tree_weights", "spanning_tree", "projection_qp", "daqp_solve", "screen_rows",
                "qp_check", "row_components", "dense_problem", "facet_update", "los_margins",
                "report_figures", "speed_nearest", "speed_project", "speed_excess",
                "unicycle_rows", "body_velocity")


ENTRIES: list[Entry] = [
    Entry("candidate_graph", K.candidate_graph,
          lambda f: K.candidate_graph(f.x, 0.5, f.obs, f.sgrid, True, 0.0556, 0.9, 0.0125, 0.05),
          4.6),
    Entry("barrier_rows", K.barrier_rows,
          lambda f: K.barrier_rows(f.x, f.edges, f.d, f.d, f.sgrid, f.rp, 0.0, f.verts, True, True,
                                   False, True), 3.6),
    Entry("verify_step", K.verify_step,
          lambda f: K.verify_step(f.x, np.zeros_like(f.x), f.edges, f.obs, f.vp, True, True, 0.033,
                                  4), 2.3),
    Entry("edge_thickness", K.edge_thickness,
          lambda f: K.edge_thickness(f.x, f.edges, f.obs, f.sgrid, 0.0556, 0.9, 0.0125, 0.05,
                                     True), 0.5),
    Entry("violations", K.violations,
          lambda f: K.violations(f.x, f.edges, f.obs, f.vp, True, True), 0.4),
    Entry("candidate_edges", K.candidate_edges,
          lambda f: K.candidate_edges(f.x, 0.5, f.obs, True), 0.4),
    Entry("segments_occluded", K.segments_occluded,
          lambda f: K.segments_occluded(f.x, f.x[::-1].copy(), f.obs), 0.4),
    Entry("segment_clearance", K.segment_clearance,
          lambda f: K.segment_clearance(f.x, f.x[::-1].copy(), f.obs, 0.1, True), 0.3),
    Entry("point_distance", K.point_distance, lambda f: K.point_distance(f.x, f.obs, 0.04), 0.2),
    Entry("signed_distance", K.signed_distance, lambda f: K.signed_distance(f.x, f.obs, 0.04), 0.2),
    Entry("contains", K.contains, lambda f: K.contains(f.x, f.obs), 0.2),
    Entry("pairs_within", K.pairs_within, lambda f: K.pairs_within(f.x, 0.5), 0.3),
    Entry("points_near", K.points_near, lambda f: K.points_near(f.x, f.sgrid, 0.1), 0.8),
    Entry("tree_weights", K.tree_weights,
          lambda f: K.tree_weights(f.x, f.x, f.edges, f.d, 0.5, 10.0, f.x[0], np.eye(2), True),
          0.6),
    Entry("spanning_tree", K.spanning_tree,
          lambda f: K.spanning_tree(4, f.edges, _i(4), f.d, np.zeros(2, dtype=np.bool_)), 1.6),
    Entry("speed_nearest", K.speed_nearest,
          lambda f: K.speed_nearest(f.x, 0.0, f.verts, f.verts, 0.1), 0.4, "qp"),
    Entry("speed_project", K.speed_project, lambda f: K.speed_project(f.x, 0.0, f.verts, 0.1), 0.3),
    Entry("screen_rows", K.screen_rows,
          lambda f: K.screen_rows(_col(f, 0), f.x[:2].copy(), _col(f, 1), f.x[:2].copy(), f.d,
                                  f.x, 0.02), 0.5),
    Entry("speed_excess", K.speed_excess, lambda f: K.speed_excess(f.x, 0.0, f.verts, 0.1), 0.2,
          "qp"),
    Entry("qp_check", K.qp_check,  # calls speed_excess
          lambda f: K.qp_check(_col(f, 0), f.x[:2].copy(), _col(f, 1), f.x[:2].copy(), f.d, f.x,
                               np.zeros(2, dtype=np.bool_), 1e-7, 0.0, f.verts, 0.1), 0.2, "qp"),
    Entry("los_margins", K.los_margins, lambda f: K.los_margins(f.d, 0.5, 0.01, 1.0), 0.1),
    Entry("row_components", K.row_components,
          lambda f: K.row_components(_col(f, 0), _col(f, 1), np.ones(2, dtype=np.bool_), 4, 16),
          1.2),
    Entry("dense_problem", K.dense_problem,
          lambda f: K.dense_problem(_col(f, 0), f.x[:2].copy(), _col(f, 1), f.x[:2].copy(), f.d,
                                    np.ones(2, dtype=np.bool_), np.arange(4), 4, _col(f, 0),
                                    _col(f, 1), f.verts, 0.1, 0.2, 1e-7), 1.0),
    Entry("projection_qp", K.projection_qp,
          lambda f: K.projection_qp(-f.x[0].copy(), np.ones((1, 2)), np.array([1.0, 1.0, 0.5]),
                                    np.array([-1.0, -1.0, -1e30]), 1e-12, 50), 3.7),
    Entry("report_figures", K.report_figures,  # calls speed_nearest
          lambda f: K.report_figures(f.x, f.x, f.edges, _i(4), np.array([4]), 0.0, f.verts,
                                     f.verts, 0.1), 0.7, "qp"),
    Entry("greedy_accept", K.greedy_accept, lambda f: K.greedy_accept(f.x, f.x[:1].copy(), 2, 0.08),
          0.3),
    Entry("configuration_scores", K.configuration_scores,
          lambda f: K.configuration_scores(f.x, np.arange(2), np.stack([f.x[:2], f.x[2:]]), _i(4),
                                           1, f.obs, 0.5, 1), 1.0),
    Entry("team_figures", K.team_figures,
          lambda f: K.team_figures(f.x, _i(4), 1, f.obs, 0.5, True), 3.5, "team"),
    Entry("waypoints", K.waypoints,
          lambda f: K.waypoints(f.x, f.x[::-1].copy(), _i(4), f.verts, np.zeros((4, 1)), f.obs,
                                0.05), 1.4, "team"),
    Entry("observations", K.observations,
          lambda f: K.observations(f.x, _i(4), 1, f.x, f.x, f.edges, f.sgrid, 6, 4), 2.7, "team"),
    Entry("team_step", K.team_step,  # calls the three above
          lambda f: K.team_step(f.x, f.x, f.x[::-1].copy(), _i(4), 1, f.obs, 0.5, _i(4), f.verts,
                                np.zeros((4, 1)), 0.05, f.sgrid, 6, 4, np.bool_(True),
                                np.full((4, 5), -1, dtype=np.int64), *K.lambda_cache(1, 4, 1),
                                np.int64(0)), 1.7, "team"),
    Entry("clip_saturate", K.clip_saturate, lambda f: K.clip_saturate(f.x, 1.0, 0.2, 0.2), 0.2),
    Entry("facet_update", K.facet_update,
          lambda f: K.facet_update(f.x, _col(f, 0), _col(f, 1), f.verts, 0.1, 1, False), 0.6),
    Entry("daqp_solve", K.daqp_solve,
          lambda f: K.daqp_solve(np.eye(2), -f.x[0].copy(), np.ones((1, 2)),
                                 np.array([1.0, 1.0, 0.5]), np.array([-1.0, -1.0, -1e30]),
                                 K.daqp_settings()), 0.5),
    Entry("task_distances", K.task_distances,
          lambda f: K.task_distances(f.x, _i(4), f.x[:1].copy(), np.zeros(1)), 0.3),
    Entry("region_distances", K.region_distances, lambda f: K.region_distances(
        f.x, _i(4), f.x[:1].copy(), np.zeros(1), np.zeros(1, dtype=np.bool_)), 0.2),
    Entry("task_command", K.task_command, lambda f: K.task_command(
        f.x, f.x[::-1].copy(), f.x, _i(4), _i(1) == 0, f.edges, 2.0, 1.0, 0.2), 0.3),
    Entry("cost_to_go", K.cost_to_go, lambda f: K.cost_to_go(
        f.x, f.x[::-1].copy(), np.zeros((4, 4)), f.obs, 0.05, True), 2.5),
    Entry("new_target_waypoints", K.new_target_waypoints, lambda f: K.new_target_waypoints(
        f.x, f.x[::-1].copy(), f.x, np.zeros((4, 4)), f.obs, 0.05,
        np.full((4, 5), -1, dtype=np.int64)), 0.8),
    Entry("relax_angles", K.relax_angles, lambda f: K.relax_angles(f.d.copy(), 0.5, 200), 0.3),
    Entry("chain_parents", K.chain_parents,
          lambda f: K.chain_parents(f.edges, _i(len(f.x)), _i(len(f.x))), 1.0),
    Entry("chain_targets", K.chain_targets, lambda f: K.chain_targets(
        f.x, f.x[:, 0].copy(), _i(4), 1, np.ones(4, dtype=np.bool_), f.x.copy(), np.int64(0),
        f.x[0].copy(), f.x.copy(), f.edges), 1.2, "", ("chain_parents",)),
    Entry("heading_dirs", U.heading_dirs, lambda f: U.heading_dirs(f.d), 0.2),
    Entry("body_centers", U.body_centers, lambda f: U.body_centers(f.x, f.d, 0.05), 0.2),
    Entry("controlled_points", U.controlled_points, lambda f: U.controlled_points(f.x, f.d, 0.05),
          0.2),
    Entry("unicycle_velocities", U.unicycle_velocities,
          lambda f: U.unicycle_velocities(f.d, f.x, 0.033, 0.05, 4.5), 0.3),
    Entry("unicycle_step", U.unicycle_step,
          lambda f: U.unicycle_step(f.x, f.d, f.x, 0.033, 0.05, 4.5), 0.3),
    Entry("body_velocity", U.body_velocity, lambda f: U.body_velocity(f.x, f.x), 0.2),
    Entry("unicycle_rows", U.unicycle_rows, lambda f: W.unicycle_rows_call(f), 1.3),
    Entry("filter_fast", K.filter_fast, lambda f: W.filter_call(f), 6.0, "fused", _FUSED_CALLS),
    Entry("filter_batch", K.filter_batch, lambda f: W.batch_call(f), 3.0, "fused", _FUSED_CALLS),
    Entry("env_batch", K.env_batch, lambda f: W.advance_call(f), 25.0, "env",
          ("team_step", "task_distances")),
    Entry("nominal_batch", K.nominal_batch, lambda f: W.nominal_call(f), 10.0, "env",
          ("team_figures", "cost_to_go", "chain_parents")),
    Entry("nominal_commands", K.nominal.nominal_commands, lambda f: W.commands_call(f), 0.7),
]
