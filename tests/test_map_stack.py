"""``kernels.map_stack``: the maps' kernel constants stacked on a map axis. Oracle: each map's
own arrays, which every row must slice back to exactly, after a build and after rows are
replaced in place or by a rebuild."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from mlccst_env.kernels.map_stack import (
    OBSTACLE_LAYOUT,
    SAMPLE_GRID_LAYOUT,
    MapStack,
    map_obstacles,
    map_samples,
)
from mlccst_env.scenarios import load_scenario
from mlccst_env.world.scene import scene


@njit(cache=False)
def _obstacle_row(obs, lens, p):  # the helpers have no Python wrapper of their own
    return map_obstacles(obs, lens, p)


@njit(cache=False)
def _sample_row(sgrid, lens, p):
    return map_samples(sgrid, lens, p)


LAYOUT = {"obs": OBSTACLE_LAYOUT, "sgrid": SAMPLE_GRID_LAYOUT, "nodes": "rows", "ep": None}


def _map(name: str) -> dict:
    sc = load_scenario(name, 8)
    sn = scene(sc)
    return {"obs": sc.obstacles.kernel_arrays(), "sgrid": sn.sample_grid,
            "nodes": np.asarray(sn.roadmap.nodes, dtype=np.float64).reshape(-1, 2),
            "ep": np.array([sc.limits.dt, sc.limits.r_comm])}


def _assert_rows(stack: MapStack, maps: list[dict]) -> None:
    a, lens = stack.arrays, stack.lengths
    for p, m in enumerate(maps):
        for got, want in zip(_obstacle_row(a["obs"], lens["obs"], p), m["obs"], strict=True):
            assert got.dtype == want.dtype and got.flags.c_contiguous
            np.testing.assert_array_equal(got, want)
        for got, want in zip(_sample_row(a["sgrid"], lens["sgrid"], p), m["sgrid"],
                             strict=True):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(a["nodes"][p, :lens["nodes"][p, 0]], m["nodes"])
        np.testing.assert_array_equal(a["ep"][p], m["ep"])


def test_rows_slice_back_to_each_maps_arrays_after_builds_and_replacements():
    maps = [_map(f"random:{s}") for s in (1, 2, 3)] + [_map("paper")]
    stack = MapStack(maps, LAYOUT)
    assert stack.count == 4
    _assert_rows(stack, maps)
    cap = stack.capacity("nodes")
    small = min(range(4), key=lambda p: len(maps[p]["nodes"]))
    maps[0] = maps[small]  # fits: replaced in place, capacities kept
    stack.set(0, maps[0])
    assert stack.capacity("nodes") == cap
    _assert_rows(stack, maps)
    big = dict(maps[1], nodes=np.zeros((cap + 1, 2)))  # longer than the room: a rebuild
    maps[1] = big
    stack.set(1, big)
    assert stack.capacity("nodes") > cap
    _assert_rows(stack, maps)


def test_a_map_without_obstacles_and_bad_input():
    from mlccst_env.geometry import Obstacles

    empty = _map("random:1")
    empty["obs"] = Obstacles.from_polygons([]).kernel_arrays()
    maps = [empty, _map("random:2")]
    stack = MapStack(maps, LAYOUT)
    _assert_rows(stack, maps)
    with pytest.raises(ValueError, match="at least one map"):
        MapStack([], LAYOUT)
    with pytest.raises(ValueError, match="layout"):
        MapStack([dict(empty, obs=empty["obs"][:3])], LAYOUT)
