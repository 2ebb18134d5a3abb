"""The map generator: every generated map valid by checks independent of the generator's own
(numpy geometry and a finer grid; the loader's and assign_targets' checks on top), seeded and
deterministic across processes, knobs validated, redraws counted, exact TOML round trip."""

import hashlib
import subprocess
import sys

import numpy as np
import pytest

from mlccst_env.errors import ConfigError, ScenarioError
from mlccst_env.geometry import Obstacles, box
from mlccst_env.scenarios import (
    MapGenerator,
    Scenario,
    Subgroup,
    generate,
    load_scenario,
    scenario_from_dict,
    scenario_source,
    scenario_to_dict,
    scenario_to_toml,
    write_scenario,
)
from mlccst_env.scenarios.audit import audit_map
from mlccst_env.scenarios.generate import REASONS, parse_random
from mlccst_env.world.tasks import (
    assign_targets,
    task_configuration,
    task_configuration_score,
)

# --------------------------------------------------------------------- checks


def check_map(sc, gen: MapGenerator, cell: float = 0.01):
    """Every property the issue asks for: the independent audit (numpy geometry, a finer
    grid; :mod:`mlccst_env.scenarios.audit`), the loader's own validation and the score
    assign_targets uses."""
    gap = min(gen.gap, gen.door_width[0])  # pieces of one door wall are a door apart
    assert audit_map(sc, gap=gap, cell=cell) == [], sc.name
    again = scenario_from_dict(scenario_to_dict(sc))  # explicit starts checked on load
    assert again.num_robots == sc.num_robots == gen.num_robots
    x = np.concatenate([g.positions for g in sc.subgroups])
    assert sc.check_positions(x, strict=True) is None  # the start sampler's margins
    config = task_configuration(sc, assign_targets(sc, x, "holdable"))
    assert task_configuration_score(sc, config) == 1


def test_the_audit_finds_what_is_wrong():
    sc = generate(2, num_robots=8)
    assert audit_map(sc) == []
    x = np.concatenate([g.positions for g in sc.subgroups])
    far = x.copy()
    far[0] = x[0] + 5 * (x[0] - x.mean(axis=0))  # one robot far from the others
    subs = []
    start = 0
    for g in sc.subgroups:
        subs.append(Subgroup(g.behavior, g.site, g.count, g.radius,
                             far[start:start + g.count]))
        start += g.count
    broken = Scenario(sc.name, sc.workspace, sc.obstacles, tuple(subs), sc.limits)
    problems = audit_map(broken)
    assert any("starts' LOS graph is disconnected" in p for p in problems)
    walled = Scenario(sc.name, sc.workspace, Obstacles.from_polygons(
        [*sc.obstacles.polygons(), box(sc.workspace[0], [sc.workspace[1, 0], 0.0]) * 1.0]),
        sc.subgroups, sc.limits)
    assert audit_map(walled)  # a wall over half the map: starts or sites inside it


# --------------------------------------------------------------------- properties


@pytest.mark.parametrize("n, seeds", [(8, range(0, 12)), (16, range(100, 106)),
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
    for seed in range(2):
        sc = gen.generate(seed)
        check_map(sc, gen, cell=0.015)  # the generator's clearance 0.06 = r_obs + 0.02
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
    drawn = doors.draw(0)
    sc = drawn.scenario
    assert sc.obstacles.num_polygons in (2, 3)  # one wall, 1 or 2 doors
    assert drawn.obstacles == 1  # ... and one obstacle, as the knob counts it
    lo, hi = sc.obstacles.bounds()
    span = np.maximum.reduce(hi) - np.minimum.reduce(lo)
    assert np.isclose(span, sc.workspace[1] - sc.workspace[0]).any()  # border to border


def test_a_door_wall_counts_as_one_obstacle():
    gen = MapGenerator(num_robots=8, obstacles=2, kinds=["door", "box"])
    maps = [gen.draw(s) for s in range(6)]
    assert [m.obstacles for m in maps] == [2] * 6
    assert any(m.scenario.obstacles.num_polygons > 2 for m in maps)  # some have a door wall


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


def test_no_seed_is_a_fresh_map_named_by_its_seed():
    """``seed=None`` is what the message of a bad seed promises (None or an integer >= 0):
    a fresh map, whose seed is kept so that it can be drawn again."""
    gen = MapGenerator(num_robots=8)
    fresh = gen.draw(None)
    assert fresh.seed >= 0 and fresh.scenario.name == f"random:{fresh.seed}"
    assert scenario_to_toml(gen.generate(fresh.seed)) == scenario_to_toml(fresh.scenario)
    assert generate(None, num_robots=8).name != fresh.scenario.name  # another one each time


def test_an_unknown_knob_is_named_with_the_near_miss():
    with pytest.raises(ConfigError, match=r"generate: unknown knob 'obstacle_sise'; did you "
                                          r"mean 'obstacle_size'\?"):
        generate(0, obstacle_sise=0.3)
    with pytest.raises(ConfigError, match=r"unknown knob 'colour' \(known: behaviors, "):
        MapGenerator(colour="red")
    with pytest.raises(ConfigError, match="did you mean 'num_robots'"):
        MapGenerator().replace(num_robot=8)


def test_bad_seed_and_spelling():
    with pytest.raises(ConfigError, match="seed must be None or an integer >= 0, got -1"):
        generate(-1)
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
