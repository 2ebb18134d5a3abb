"""Generated maps made ahead in a worker process (``scenarios.prefetch``). Oracle: the env that
makes its own maps; with the prefetcher every copy's observations are the same, step for step,
across staggered resets, and most resets take a prefetched map."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch

from mlccst_env.errors import ConfigError, ScenarioError
from mlccst_env.scenarios import MapGenerator
from mlccst_env.scenarios.prefetch import (
    SCENE_PARTS,
    MapPrefetcher,
    next_map_seed,
    take_or_generate,
)
from mlccst_env.torchrl import LOSCoordinationEnv
from mlccst_env.world.scene import scene

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


def _rollout(workers: int, steps: int = 60):
    env = LOSCoordinationEnv(num_envs=3, num_robots=8, max_cycles=20, scenario="random",
                             shield="mlccst", episode_lengths=(8, 20), map_workers=workers)
    env.set_seed(5)
    td = env.reset()
    rng = np.random.default_rng(0)
    out, seeds = [], set()
    for _ in range(steps):
        td["robot", "action"] = torch.from_numpy(rng.uniform(-1, 1, (3, 8, 2))
                                                 .astype(np.float32))
        o, td = env.step_and_maybe_reset(td)
        out.append(o["next", "robot", "observation"].clone())
        seeds.update(c.unwrapped.map_seed for c in env.copies)
    counts = None if env.prefetch is None else (env.prefetch.hits, env.prefetch.misses)
    env.close()
    return torch.stack(out), counts, seeds


def test_prefetched_maps_are_the_maps_the_env_makes_itself():
    want, none, seeds = _rollout(0)
    got, (hits, misses), seeds_got = _rollout(1)
    assert none is None and seeds_got == seeds and len(seeds) > 6  # several maps a copy
    torch.testing.assert_close(got, want, rtol=0, atol=0)
    assert misses == 3  # the seeded first resets; every later one was made ahead
    assert hits >= 6


def _flags(obj, path="sc", out=None, depth=0) -> dict:
    """Every array reachable from ``obj`` by attributes and tuples: its writeable flag."""
    out = {} if out is None else out
    if isinstance(obj, np.ndarray):
        out[path] = obj.flags.writeable
    elif isinstance(obj, tuple):
        for i, v in enumerate(obj):
            _flags(v, f"{path}[{i}]", out, depth + 1)
    elif depth < 4 and hasattr(obj, "__dict__"):
        for k, v in vars(obj).items():
            _flags(v, f"{path}.{k}", out, depth + 1)
    return out


def test_a_prefetched_map_is_as_read_only_as_the_one_the_env_makes():
    maps = MapGenerator(num_robots=8, num_subgroups=2)
    pre = MapPrefetcher(maps, workers=1)
    try:
        pre.ahead(11)
        got = pre.take(11)
    finally:
        pre.close()
    want = maps.generate(11)
    assert got is not None and pre.hits == 1
    assert "_kernel_arrays" not in vars(got.obstacles)  # the caches are rebuilt here
    got.obstacles.kernel_arrays(), got.groups, got.sites, got.radii  # noqa: B018 - build
    # them as generate() and the scene's task regions did
    # the worker built the scene's first parts too: as a reset here builds them
    made = scene(got).__dict__
    assert all(k in made for k in SCENE_PARTS)
    for k in SCENE_PARTS:
        getattr(scene(want), k)
    np.testing.assert_array_equal(made["roadmap"].dist, scene(want).roadmap.dist)
    assert made["roadmap"].obstacles is got.obstacles  # one obstacle set, as in the env
    flags = _flags(want)
    assert flags and not all(flags.values())  # the fields' arrays are read-only
    assert _flags(got) == flags
    np.testing.assert_array_equal(got.obstacles.vertices, want.obstacles.vertices)


def test_the_next_map_seed_is_the_next_resets_draw_and_moves_nothing():
    rng = np.random.default_rng(7)
    state = copy.deepcopy(rng.bit_generator.state)
    seed = next_map_seed(rng)
    assert rng.bit_generator.state == state
    assert seed == int(rng.integers(2**63 - 1))


def test_a_worker_that_fails_leaves_the_env_its_own_error():
    impossible = MapGenerator(num_robots=8, num_subgroups=2, obstacles=40, max_draws=1)
    pre = MapPrefetcher(impossible, workers=1)
    try:
        pre.ahead(3)
        assert pre.take(3) is None and pre.misses == 1  # the worker raised: not an error here
        pre.ahead(4)  # and no more asking after that
        assert pre.take(4) is None
        with pytest.raises(ScenarioError):  # the env's own call says what is wrong
            take_or_generate(pre, impossible, 3)
    finally:
        pre.close()
    assert take_or_generate(None, MapGenerator(num_robots=8, num_subgroups=2), 1).name \
        == "random:1"
    with pytest.raises(TypeError, match="not pickled"):
        pickle.dumps(pre)
    with pytest.raises(ConfigError, match="scenario='random'"):
        LOSCoordinationEnv(num_envs=2, num_robots=8, map_workers=1)
    with pytest.raises(ConfigError, match="map_workers"):
        LOSCoordinationEnv(num_envs=2, num_robots=8, scenario="random", map_workers=-1)
