"""Scenarios: built-in layout, seeded valid starts, TOML loading and its error messages."""

import numpy as np
import pytest

from mlccst_env import graph
from mlccst_env.errors import ConfigError, MLCCSTError, ScenarioError
from mlccst_env.scenarios import (
    Behavior,
    assign_targets,
    list_scenarios,
    load_scenario,
)

GOOD = """
name = "two_rooms"
workspace = [[-1.6, -1.0], [1.6, 1.0]]
dt = 0.033
[params]
r_comm = 0.6
[[obstacles]]
vertices = [[-0.2, -0.5], [0.2, -0.5], [0.2, 0.5], [-0.2, 0.5]]
[[subgroups]]
behavior = "rendezvous"
site = [1.0, 0.5]
positions = [[-1.0, 0.0], [-0.9, 0.1]]
[[subgroups]]
behavior = "circle"
site = [-1.0, 0.5]
radius = 0.25
count = 8
start = [[-1.4, -0.6], [-0.9, 0.2]]
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_paper_defaults():
    sc = load_scenario("paper")
    assert "paper" in list_scenarios()
    assert sc.num_robots == 40 and sc.num_subgroups == 4
    assert [g.behavior for g in sc.subgroups] == [Behavior.RENDEZVOUS] + [Behavior.CIRCLE] * 3
    assert np.allclose(sc.workspace, [[-1.6, -1.0], [1.6, 1.0]])
    assert sc.dt == sc.limits.dt == 0.033
    assert sc.limits.r_comm == 0.5
    sites = sc.sites
    assert np.max(np.linalg.norm(sites[:, None] - sites[None], axis=2)) <= 1.5


@pytest.mark.parametrize("n", [4, 7, 40, 41, 64])
def test_paper_counts_and_valid_start(n):
    sc = load_scenario("paper", num_robots=n)
    counts = [g.count for g in sc.subgroups]
    assert sum(counts) == n and max(counts) - min(counts) <= 1
    x = sc.sample_positions(np.random.default_rng(n))
    assert x.shape == (n, 2)
    assert sc.check_positions(x, strict=False) is None
    e = graph.los_edges(x, sc.obstacles, sc.limits.r_comm)
    assert graph.is_connected(n, e)
    assert graph.subgroup_connectivity(sc.groups, e)[0].all()
    assert np.all(sc.obstacles.distance(x) >= 2 * sc.limits.r_obs)


def test_sampling_is_seeded():
    sc = load_scenario("paper")
    a = sc.sample_positions(np.random.default_rng(3))
    b = sc.sample_positions(np.random.default_rng(3))
    c = sc.sample_positions(np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_paper_obstacles_cut_straight_lines_between_start_and_sites():
    sc = load_scenario("paper")
    x = sc.sample_positions(np.random.default_rng(0))
    t = assign_targets(sc, x)
    occluded = sc.obstacles.segments_occluded(x, t)
    for g in range(sc.num_subgroups):  # every subgroup has robots whose straight path is blocked
        assert occluded[sc.groups == g].any()


def test_circle_slots_even_and_on_circle():
    sc = load_scenario("paper")
    x = sc.sample_positions(np.random.default_rng(1))
    t = assign_targets(sc, x)
    for g, sub in enumerate(sc.subgroups):
        tg = t[sc.groups == g]
        if sub.behavior is Behavior.RENDEZVOUS:
            assert np.allclose(tg, sub.site)
            continue
        assert np.allclose(np.linalg.norm(tg - sub.site, axis=1), sub.radius)
        ang = np.sort(np.arctan2(*(tg - sub.site).T[::-1]))
        gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
        assert np.allclose(gaps, 2 * np.pi / len(tg))


def test_toml_roundtrip(tmp_path):
    sc = load_scenario(write(tmp_path, GOOD))
    assert sc.name == "two_rooms" and sc.num_robots == 10
    assert sc.limits.r_comm == 0.6
    x = sc.sample_positions(np.random.default_rng(0))
    assert np.allclose(x[:2], [[-1.0, 0.0], [-0.9, 0.1]])
    assert load_scenario(str(write(tmp_path, GOOD)), r_safe=0.05).limits.r_safe == 0.05


@pytest.mark.parametrize(
    "old,new,needle",
    [
        ('dt = 0.033', 'dt = 0.033\ncolour = "red"', "colour"),
        ('radius = 0.25', 'radius = 0.25\nspeed = 1.0', "speed"),
        ('vertices = [[-0.2', 'holes = []\nvertices = [[-0.2', "holes"),
        ('r_comm = 0.6', 'r_comm = 0.6\nbogus = 1', "bogus"),
        ('behavior = "circle"', 'behavior = "spiral"', "spiral"),
        ('site = [1.0, 0.5]', 'site = [1.0, 0.5, 2.0]', "subgroups[0].site"),
        ('workspace = [[-1.6, -1.0], [1.6, 1.0]]', 'workspace = [1.6, 1.0]', "workspace"),
        ('positions = [[-1.0, 0.0], [-0.9, 0.1]]', 'positions = [[0.0, 0.0], [-0.9, 0.1]]',
         "robot 0"),
        ('positions = [[-1.0, 0.0], [-0.9, 0.1]]', 'positions = [[-1.0, 0.0], [-0.99, 0.0]]',
         "robots 0 and 1 are too close"),
        ('positions = [[-1.0, 0.0], [-0.9, 0.1]]', 'positions = [[-1.0, 0.0], [-1.7, 0.1]]',
         "robot 1"),
        ('radius = 0.25\n', '', "radius"),
    ],
)
def test_toml_errors_name_the_problem(tmp_path, old, new, needle):
    assert old in GOOD
    with pytest.raises(ScenarioError) as exc:
        load_scenario(write(tmp_path, GOOD.replace(old, new, 1)))
    assert needle in str(exc.value)
    assert isinstance(exc.value, MLCCSTError)


def test_toml_disconnected_start_names_subgroup(tmp_path):
    text = """
workspace = [[-1.6, -1.0], [1.6, 1.0]]
[[obstacles]]
vertices = [[-0.1, -1.0], [0.1, -1.0], [0.1, 1.0], [-0.1, 1.0]]
[[subgroups]]
behavior = "rendezvous"
site = [1.0, 0.0]
positions = [[-0.5, 0.0], [0.5, 0.0]]
"""
    with pytest.raises(ScenarioError, match="subgroup 0 is disconnected"):
        load_scenario(write(tmp_path, text))
    text2 = text.replace("[0.5, 0.0]]", "[-0.6, 0.0]]") + """
[[subgroups]]
behavior = "rendezvous"
site = [1.0, 0.0]
positions = [[0.5, 0.0]]
"""
    with pytest.raises(ScenarioError, match="global LOS graph is disconnected"):
        load_scenario(write(tmp_path, text2))


def test_sampled_infeasible_start_refused(tmp_path):
    text = GOOD.replace("start = [[-1.4, -0.6], [-0.9, 0.2]]",
                        "start = [[-1.4, -0.6], [-1.39, -0.59]]")
    with pytest.raises(ScenarioError, match=r"count = 8: at most 1 robots fit"):
        load_scenario(write(tmp_path, text))  # cannot fit: refused on load, before sampling
    text = GOOD.replace("start = [[-1.4, -0.6], [-0.9, 0.2]]",  # room, but inside the obstacle
                        "start = [[-0.15, -0.45], [0.15, 0.45]]")
    sc = load_scenario(write(tmp_path, text))
    with pytest.raises(ScenarioError, match="no valid start after"):
        sc.sample_positions(np.random.default_rng(0))


def test_other_errors(tmp_path):
    with pytest.raises(ScenarioError, match="does-not-exist.toml"):
        load_scenario(tmp_path / "does-not-exist.toml")
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'"):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match="num_robots must be an int >= 4"):
        load_scenario("scale", num_robots=2)
    with pytest.raises(ConfigError, match="unknown world limit"):
        load_scenario("paper", warp=9)
    with pytest.raises(ScenarioError, match="explicit start positions for 10 robots"):
        load_scenario(write(tmp_path, GOOD), num_robots=12)
    with pytest.raises(ScenarioError, match="num_robots"):
        load_scenario("paper", num_robots=3)
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(write(tmp_path, "workspace = [[", "bad.toml"))


def test_toml_text_or_an_unusable_path_is_named_not_an_os_error():
    """The text of a scenario file where its path belongs: the project's error naming the
    argument (it was a bare ``OSError``, 'File name too long'), and what to call instead."""
    import sys

    from mlccst_env.scenarios import scenario_from_dict

    tomllib = pytest.importorskip("tomllib" if sys.version_info >= (3, 11) else "tomli")

    text = GOOD * 3  # longer than a file name may be
    with pytest.raises(ScenarioError, match=r"load_scenario: name_or_path is TOML text "
                                            r"\('name = \"two_rooms\"'.*scenario_from_dict"):
        load_scenario(text)
    assert scenario_from_dict(tomllib.loads(GOOD)).name == "two_rooms"  # the way it names
    with pytest.raises(ScenarioError, match="name_or_path 'xxxx.* is neither a scenario name "
                                            "nor a usable file path"):
        load_scenario("x" * 300)


@pytest.mark.parametrize("n", [64, 256, 1024])
def test_scale_family_keeps_density_and_starts_connected(n):
    sc = load_scenario("scale", num_robots=n)
    assert sc.num_robots == n and sc.num_subgroups == 4
    area = np.prod(sc.workspace[1] - sc.workspace[0])
    assert n / area == pytest.approx(1 / 0.3**2, rel=0.15)  # robots per m^2, any N
    assert sc.obstacles.num_polygons / area == pytest.approx(1 / 1.2**2, rel=0.45)
    x1 = sc.sample_positions(np.random.default_rng(1))
    x2 = sc.sample_positions(np.random.default_rng(2))
    assert sc.check_positions(x1) is None and not np.array_equal(x1, x2)


def test_start_box_beside_explicit_positions_is_refused(tmp_path):
    from mlccst_env.errors import ScenarioError
    from mlccst_env.scenarios import load_scenario

    p = tmp_path / "both.toml"
    p.write_text('name = "both"\nworkspace = [[-1, -1], [1, 1]]\n[[subgroups]]\n'
                 'behavior = "rendezvous"\nsite = [0.5, 0.5]\n'
                 'positions = [[0.0, 0.0], [0.1, 0.0]]\nstart = [[-0.5, -0.5], [0.5, 0.5]]\n')
    with pytest.raises(ScenarioError, match="both 'positions' and 'start'"):
        load_scenario(str(p))


@pytest.mark.parametrize(("name", "n"), [("paper", 8), ("random:3", 8), ("scale", 16)])
def test_a_drawn_start_is_checked_as_check_start_would(name, n):
    """sample_start checks a full draw with the box and graph tests only (the draw keeps
    the other margins): the same verdict and message as check_start on every draw, valid
    and rejected ones."""
    from mlccst_env.scenarios.sampling import _draw, _drawn_why, check_start

    sc = load_scenario(name, num_robots=n)
    rng = np.random.default_rng(4)
    verdicts = set()
    for _ in range(150):
        x = _draw(sc, rng)
        if x is None:
            continue
        why = check_start(sc, x, strict=False)
        assert _drawn_why(sc, x) == why
        verdicts.add(why is None)
    assert True in verdicts
    if name == "paper":  # its draws are often disconnected: rejected ones compared too
        assert False in verdicts
