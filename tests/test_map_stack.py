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
    maps[0] = maps[small]  # fits: replaced in place, the same arrays
    nodes, obstacles = stack.arrays["nodes"], stack.arrays["obs"]
    stack.set(0, maps[0])
    assert stack.arrays["nodes"] is nodes and stack.arrays["obs"] is obstacles
    _assert_rows(stack, maps)
    maps[2] = dict(maps[2], ep=np.zeros(3))  # a fixed entry of another shape: a rebuild
    with pytest.raises(ValueError):  # the other maps' ep have 2 entries: they cannot stack
        stack.set(2, maps[2])
    maps[2] = dict(maps[2], ep=np.zeros(2))
    stack.set(2, maps[2])
    _assert_rows(stack, maps)
    with pytest.raises(IndexError, match="row 4"):
        stack.set(4, maps[0])
    with pytest.raises(IndexError, match="row -1"):
        stack.set(-1, maps[0])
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


def test_the_batch_shield_rebuilds_every_row_after_a_spell_it_did_not_apply():
    """A copy that moved to a new map while the batch could not be batched (another copy's
    filter had no fast path) gets its row rebuilt once the batch applies again."""
    import copy

    from mlccst_env.kernels.fused_filter import stack_filters
    from mlccst_env.torchrl import LOSCoordinationEnv

    env = LOSCoordinationEnv(num_envs=3, num_robots=8, scenario="random", shield="mlccst")
    env.set_seed(3)
    env.reset()
    bs = env.batch_shield
    assert bs.applies() and bs.per_copy
    c0, c1 = env.copies[0], env.copies[1]
    kept = c0.filter
    slow = copy.copy(kept)
    slow.fast_path = None
    c0.filter = slow
    assert not bs.applies()
    c1.reset(seed=99)  # a new map, and its filter, while the batch does not apply
    assert not bs.applies()
    c0.filter = kept
    assert bs.applies()
    want = stack_filters([c.filter.fast_path.args for c in env.copies])
    got = bs.setups
    for name in ("obs", "sgrid"):
        for r in range(3):
            lens_w, lens_g = want.lengths[name][r], got.lengths[name][r]
            np.testing.assert_array_equal(lens_w, lens_g)
            col = 0
            for kind, a_w, a_g in zip(LAYOUT[name], want.arrays[name], got.arrays[name],
                                      strict=True):
                if kind == "rows":
                    n = lens_w[col]
                    col += 1
                    np.testing.assert_array_equal(a_g[r, :n], a_w[r, :n])
                else:
                    np.testing.assert_array_equal(a_g[r], a_w[r])
    for name in ("fp", "ip", "rp", "vp", "mean", "cov"):
        np.testing.assert_array_equal(got.arrays[name], want.arrays[name])
