"""The map generator: every generated map valid by checks independent of the generator's own
(numpy geometry and a finer grid; the loader's and assign_targets' checks on top), seeded and
deterministic across processes, knobs validated, redraws counted, exact TOML round trip."""

import hashlib
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from mlccst_env.errors import ConfigError, ScenarioError
from mlccst_env.geometry import point_segment_distance, segment_segment_distance, segments_intersect
from mlccst_env.scenarios import (
    MapGenerator,
    generate,
    load_scenario,
    scenario_from_dict,
    scenario_source,
    scenario_to_dict,
    scenario_to_toml,
    write_scenario,
)
from mlccst_env.scenarios.generate import REASONS, parse_random
from mlccst_env.world.tasks import (
    SLOT_SLACK,
    assign_targets,
    task_configuration,
    task_configuration_score,
)

# --------------------------------------------------------------------- independent checks


def _edges(polys):
    a = np.concatenate(polys)
    b = np.concatenate([np.roll(p, -1, axis=0) for p in polys])
    return a, b


def _inside(x, poly):
    """Crossing number, numpy only."""
    a, b = poly, np.roll(poly, -1, axis=0)
    y = x[:, 1:2]
    cross = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = a[None, :, 0] + (y - a[None, :, 1]) / (b[None, :, 1] - a[None, :, 1]) * (
            b[None, :, 0] - a[None, :, 0])
    return (np.count_nonzero(cross & (x[:, :1] < xc), axis=1) % 2) == 1


def _distance(x, polys):
    """Exact distance (n,) to the union of the polygons (0 inside), numpy only."""
    a, b = _edges(polys)
    d = np.full(len(x), np.inf)
    for s in range(0, len(x), 4096):  # chunks: (4096, E) at a time
        xs = x[s:s + 4096, None]
        d[s:s + 4096] = point_segment_distance(xs, a[None], b[None]).min(axis=1)
    for p in polys:
        d[_inside(x, p)] = 0.0
    return d


def _occluded(p, q, polys):
    """Bool (S,): segment p-q meets a polygon (crosses an edge or lies inside), numpy only."""
    a, b = _edges(polys)
    hit = segments_intersect(p[:, None], q[:, None], a[None], b[None]).any(axis=1)
    for poly in polys:
        hit |= _inside(p, poly)
    return hit


def _los_connected(x, groups, polys, r):
    """(global, per-subgroup flags) of the LOS graph with links <= r, numpy + scipy only."""
    i, j = np.triu_indices(len(x), k=1)
    near = np.linalg.norm(x[i] - x[j], axis=1) <= r
    i, j = i[near], j[near]
    ok = ~_occluded(x[i], x[j], polys) if polys else np.ones(len(i), bool)
    i, j = i[ok], j[ok]
    adj = np.zeros((len(x), len(x)), bool)
    adj[i, j] = adj[j, i] = True
    whole = connected_components(adj, directed=False)[0] == 1
    flags = [connected_components(adj[np.ix_(groups == g, groups == g)], directed=False)[0] == 1
             for g in np.unique(groups)]
    return whole, flags


def check_map(sc, gen: MapGenerator):
    """Every property the issue asks for, checked without the generator's code."""
    polys = sc.obstacles.polygons()
    lim = sc.limits
    x = np.concatenate([g.positions for g in sc.subgroups])
    groups = sc.groups
    # the loader's own validation (explicit positions: safety margins and connectivity)
    again = scenario_from_dict(scenario_to_dict(sc))
    assert again.num_robots == sc.num_robots == gen.num_robots
    # obstacles: simple polygons (the loader took them), pairwise disjoint, apart by gap
    # unless both are pieces of one door wall (their doors are at least door_width wide)
    for k, p in enumerate(polys):
        for q in polys[k + 1:]:
            a, b = _edges([p])
            c, d = _edges([q])
            dist = segment_segment_distance(a[:, None], b[:, None], c[None], d[None]).min()
            assert dist >= min(gen.gap, gen.door_width[0]) - 1e-9
            assert not _inside(q[:1], p)[0] and not _inside(p[:1], q)[0]
    # the free space at r_obs is one component on a 1 cm grid (finer than the generator's)
    cell = 0.01
    lo, hi = sc.inner_workspace
    gx, gy = np.arange(lo[0], hi[0], cell), np.arange(lo[1], hi[1], cell)
    pts = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
    free = (_distance(pts, polys) >= lim.r_obs + cell / 2) if polys else np.ones(len(pts), bool)
    labels, count = ndimage.label(free.reshape(len(gy), len(gx)))
    assert count == 1, f"{sc.name}: free space in {count} components"
    # starts: inside, away from obstacles and each other (sampling margins), LOS connected
    assert np.all((x >= lo) & (x <= hi))
    if polys:
        assert _distance(x, polys).min() >= 2 * lim.r_obs - 1e-12
    d = np.linalg.norm(x[:, None] - x[None], axis=2) + np.eye(len(x)) * 9
    assert d.min() >= 2 * lim.r_safe - 1e-12
    whole, flags = _los_connected(x, groups, polys, lim.r_comm)
    assert whole and all(flags)
    # sites in free space with margins; circles clear of obstacles along their whole curve
    for g in sc.subgroups:
        assert np.all((g.site >= lo) & (g.site <= hi))
        if polys:
            assert _distance(g.site[None], polys)[0] >= 2 * lim.r_obs
            if g.radius:
                t = np.linspace(0, 2 * np.pi, 180, endpoint=False)
                ring = g.site + g.radius * np.stack([np.cos(t), np.sin(t)], axis=1)
                assert _distance(ring, polys).min() >= 2 * lim.r_obs
    # the task configuration assign_targets lays out is holdable, by its own score and by
    # the independent LOS graph with links <= (1 - SLOT_SLACK) r_comm
    config = task_configuration(sc, assign_targets(sc, x, "holdable"))
    assert task_configuration_score(sc, config) == 1
    whole, flags = _los_connected(config, groups, polys, (1 - SLOT_SLACK) * lim.r_comm)
    assert whole and all(flags)
    if polys:
        assert _distance(config, polys).min() >= 2 * lim.r_obs


# --------------------------------------------------------------------- properties


@pytest.mark.parametrize("n, seeds", [(8, range(0, 24)), (16, range(100, 108)),
                                      (40, range(200, 206))])
def test_generated_maps_are_valid(n, seeds):
    gen = MapGenerator(num_robots=n)
    for seed in seeds:
        check_map(gen.generate(seed), gen)


@pytest.mark.parametrize("knobs", [
    {"num_robots": 6, "num_subgroups": 2, "size": (2.0, 1.5), "obstacles": (1, 3)},
    {"num_robots": 12, "num_subgroups": 3, "behaviors": "random", "kinds": ["door", "l_wall"]},
    {"num_robots": 10, "obstacles": 0},
    {"num_robots": 24, "size": (5.0, 3.0), "kinds": ["convex", "u_wall"], "gap": 0.25},
])
def test_other_knobs_give_valid_maps(knobs):
    gen = MapGenerator(**knobs)
    for seed in range(3):
        sc = gen.generate(seed)
        check_map(sc, gen)
        w, h = gen.size
        assert np.allclose(sc.workspace, [[-w / 2, -h / 2], [w / 2, h / 2]])
        assert sc.num_subgroups == gen.num_subgroups


def test_obstacle_kinds_and_counts():
    gen = MapGenerator(num_robots=8, obstacles=(2, 2), kinds=["box"])
    for seed in range(4):
        sc = gen.generate(seed)
        assert sc.obstacles.num_polygons == 2
        for p in sc.obstacles.polygons():  # axis-aligned boxes
            assert len(p) == 4 and len(np.unique(np.round(p[:, 0], 12))) == 2
    doors = MapGenerator(num_robots=8, obstacles=1, kinds=["door"])
    sc = doors.generate(0)
    assert sc.obstacles.num_polygons in (2, 3)  # one wall, 1 or 2 doors
    lo, hi = sc.obstacles.bounds()
    span = np.maximum.reduce(hi) - np.minimum.reduce(lo)
    assert np.isclose(span, sc.workspace[1] - sc.workspace[0]).any()  # border to border


def test_behaviors():
    sc = generate(1, num_robots=8)
    assert [g.behavior.value for g in sc.subgroups] == ["rendezvous"] + ["circle"] * 3
    sc = generate(1, num_robots=8, behaviors=["circle", "rendezvous", "circle", "circle"])
    assert [g.behavior.value for g in sc.subgroups][:2] == ["circle", "rendezvous"]
    mixed = {tuple(g.behavior.value for g in generate(s, num_robots=8,
                                                      behaviors="random").subgroups)
             for s in range(6)}
    assert len(mixed) > 1


# --------------------------------------------------------------------- seeds


def _text(seed, **knobs):
    return scenario_to_toml(generate(seed, **knobs))


def test_same_seed_same_map_other_seed_other_map():
    assert _text(5, num_robots=8) == _text(5, num_robots=8)
    assert _text(5, num_robots=8) != _text(6, num_robots=8)
    assert load_scenario("random:5", num_robots=8).name == "random:5"
    assert scenario_to_toml(load_scenario("random:5", num_robots=8)) == _text(5, num_robots=8)


def test_same_map_in_another_process():
    here = hashlib.sha256(_text(11, num_robots=16).encode()).hexdigest()
    code = ("import hashlib; from mlccst_env.scenarios import generate, scenario_to_toml; "
            "print(hashlib.sha256(scenario_to_toml(generate(11, num_robots=16)).encode())"
            ".hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={"PYTHONHASHSEED": "123", **_env()})
    assert out.stdout.strip() == here


def _env():
    import os

    return {k: v for k, v in os.environ.items() if k != "PYTHONHASHSEED"}


# --------------------------------------------------------------------- redraws, knobs


def test_redraws_are_counted():
    gen = MapGenerator(num_robots=40)
    got = [gen.draw(s) for s in range(8)]
    assert all(set(m.redraws) == set(REASONS) for m in got)
    for m in got:  # every obstacle layout but the last was given up for a counted reason
        assert m.draws >= 1 and m.scenario.name == f"random:{m.seed}"
        assert sum(m.redraws.values()) >= m.draws - 1
    assert sum(sum(m.redraws.values()) for m in got) > 0


def test_impossible_knobs_say_why():
    gen = MapGenerator(num_robots=4, num_subgroups=1, size=(1.0, 1.0), obstacles=(40, 40),
                       max_draws=3)
    with pytest.raises(ScenarioError, match=r"no valid map in 3 obstacle layouts.*"
                                            r"obstacle_placement: 3"):
        gen.generate(0)


@pytest.mark.parametrize("knobs, match", [
    ({"num_robots": 3}, "num_robots must be an integer >= 4"),
    ({"num_robots": 8.0}, "num_robots must be an integer"),
    ({"num_subgroups": 0}, "num_subgroups must be an integer >= 1"),
    ({"size": 3.0}, r"size must be a \(width, height\) pair"),
    ({"size": (0.5, 2.0)}, "size must be a finite number >= 1"),
    ({"obstacles": (5, 2)}, "obstacles = .*lo must not exceed hi"),
    ({"obstacles": -1}, "obstacles must be an integer >= 0"),
    ({"obstacles": (1, 2, 3)}, r"obstacles must be a number or a \(lo, hi\) pair"),
    ({"kinds": ["box", "star"]}, "kinds must be a non-empty list of box"),
    ({"kinds": []}, "kinds must be a non-empty list"),
    ({"behaviors": ["circle"]}, "behaviors must be None, 'random' or 4 behaviour names"),
    ({"behaviors": ["swarm"] * 4}, "unknown behaviour"),
    ({"door_width": 0.1}, "door_width must be a finite number >= 0.16"),
    ({"gap": 0.05}, "gap must be a finite number >= 0.16"),
    ({"radius": (0.3, 0.2)}, "radius = .*lo must not exceed hi"),
    ({"clearance": 0.01}, "clearance must be a finite number >= 0.04"),
    ({"max_draws": 0}, "max_draws must be an integer >= 1"),
    ({"limits": {"r_comm": 0.6}}, "limits must be WorldLimits"),
    ({"num_robots": 1000, "size": (1.0, 1.0)}, "need a start area of"),
])
def test_bad_knobs_are_refused(knobs, match):
    with pytest.raises(ConfigError, match=match):
        MapGenerator(**knobs)


def test_bad_seed_and_spelling():
    with pytest.raises(ConfigError, match="seed must be"):
        generate(-1)
    with pytest.raises(ConfigError, match="seed must be"):
        MapGenerator().generate(None)
    with pytest.raises(ScenarioError, match="'random:SEED' needs an integer seed >= 0, got 'x'"):
        load_scenario("random:x")
    with pytest.raises(ScenarioError, match="draws a new map at every reset"):
        load_scenario("random")
    assert parse_random("random") == (True, None) and parse_random("random:7") == (True, 7)
    assert parse_random("paper") == (False, None)


# --------------------------------------------------------------------- TOML


def _same(a, b):
    assert a.name == b.name and a.limits == b.limits
    assert np.array_equal(a.workspace, b.workspace)
    assert np.array_equal(a.obstacles.vertices, b.obstacles.vertices)
    assert np.array_equal(a.obstacles.offsets, b.obstacles.offsets)
    assert len(a.subgroups) == len(b.subgroups)
    for g, h in zip(a.subgroups, b.subgroups, strict=True):
        assert g.behavior is h.behavior and g.count == h.count and g.radius == h.radius
        assert np.array_equal(g.site, h.site)
        for x, y in ((g.positions, h.positions), (g.start, h.start)):
            assert (x is None and y is None) or np.array_equal(x, y)
    assert (a.max_tries, a.jitter) == (b.max_tries, b.jitter)


@pytest.mark.parametrize("seed", [0, 3, 17])
def test_toml_round_trip_is_exact(tmp_path, seed):
    sc = generate(seed, num_robots=16, behaviors="random")
    path = write_scenario(sc, tmp_path / "map.toml", header="a generated map\nsecond line")
    text = path.read_text()
    assert text.startswith("# a generated map\n# second line\n")
    back = load_scenario(path)
    _same(sc, back)
    assert scenario_to_toml(back, "a generated map\nsecond line") == text


def test_toml_round_trip_of_the_shipped_scenarios(tmp_path):
    for name in ("paper", "narrow_doors", "concave", "cluttered"):
        sc = load_scenario(name)
        if name == "paper":  # a built-in: its name and start boxes go to the file too
            sc = sc.with_num_robots(12)
        back = load_scenario(write_scenario(sc, tmp_path / f"{name}.toml"))
        _same(sc, back)


def test_export_refuses_what_toml_cannot_hold():
    with pytest.raises(ScenarioError, match="jitter"):
        scenario_to_dict(load_scenario("scale", num_robots=16))


def test_generator_table_in_a_scenario_file(tmp_path):
    fixed = tmp_path / "fixed.toml"
    fixed.write_text('[generator]\nseed = 4\nnum_robots = 12\nobstacles = [2, 4]\n'
                     'size = [3.0, 2.0]\n[params]\nr_comm = 0.6\n')
    sc = load_scenario(fixed)
    want = MapGenerator(num_robots=12, obstacles=(2, 4), size=(3.0, 2.0),
                        limits=sc.limits).generate(4)
    _same(sc, want)
    assert sc.limits.r_comm == 0.6
    per_episode = tmp_path / "episodes.toml"
    per_episode.write_text('[generator]\nnum_robots = 12\n')
    gen = scenario_source(per_episode)
    assert isinstance(gen, MapGenerator) and gen.num_robots == 12
    assert scenario_source(per_episode, num_robots=8).num_robots == 8
    with pytest.raises(ScenarioError, match="draws a new map at every reset"):
        load_scenario(per_episode)
    bad = tmp_path / "bad.toml"
    bad.write_text('[generator]\nnum_robot = 12\n')
    with pytest.raises(ScenarioError, match=r"unknown key 'num_robot' in \[generator\]"):
        load_scenario(bad)
    bad.write_text('[generator]\nobstacles = -2\n')
    with pytest.raises(ScenarioError, match=r"bad.toml: \[generator\]: generate.obstacles"):
        scenario_source(bad)
    bad.write_text('workspace = [[0, 0], [1, 1]]\n[generator]\nseed = 1\n')
    with pytest.raises(ScenarioError, match="unknown key 'workspace'"):
        load_scenario(bad)
