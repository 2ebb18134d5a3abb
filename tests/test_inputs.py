"""Bad values at the env / scenario / config boundary: each is one clear MLCCSTError naming
the value (a one-line message through the CLI), never a traceback from numpy or tomllib, and
never a silently broken run (NaN rewards, NaN observations, a team that cannot move)."""

import gymnasium
import numpy as np
import pytest

import mlccst_env
from mlccst_env.cli import main
from mlccst_env.errors import ConfigError, MLCCSTError, ScenarioError
from mlccst_env.experiments import RolloutConfig
from mlccst_env.geometry import Obstacles
from mlccst_env.scenarios import Behavior, Scenario, Subgroup, load_scenario, scenario_from_dict
from mlccst_env.wrappers import MLCCSTShield

TOML = """name = "t"
workspace = [[-1.0, -1.0], [1.0, 1.0]]
[[subgroups]]
behavior = "rendezvous"
site = [0.0, 0.0]
count = 3
start = [[-0.3, -0.3], [0.3, 0.3]]
"""


def toml(tmp_path, text=TOML, old=None, new=None, name="s.toml"):
    p = tmp_path / name
    p.write_text(text if old is None else text.replace(old, new))
    return p


def one_line(capsys, args, tmp_path) -> str:
    try:
        rc = main([*args, "--out", str(tmp_path / "o"), "--quiet"])
    except SystemExit as exc:  # pragma: no cover - argparse
        rc = exc.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 1 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --- params that are not a mapping, dt = "fast" ------------------------------------------
@pytest.mark.parametrize("params", [[1, 2], 3, "r_comm=0.6"])
def test_params_must_be_a_mapping(params, tmp_path):
    with pytest.raises(ConfigError, match="params must be a dict"):
        mlccst_env.parallel_env(params=params)
    with pytest.raises(ConfigError, match="params must be a dict"):
        RolloutConfig(params=params)
    pytest.importorskip("stable_baselines3")
    from mlccst_env.training import TrainConfig

    with pytest.raises(ConfigError, match="params must be a dict"):
        TrainConfig(params=params)
    with pytest.raises(ScenarioError, match=r"params must be a table"):
        load_scenario(toml(tmp_path, TOML.replace('name = "t"', f'name = "t"\nparams = {params!r}'
                                                  .replace("'", '"'))))


def test_dt_fast_names_the_value(tmp_path, capsys):
    with pytest.raises(ConfigError, match="dt must be a finite number > 0, got 'fast'"):
        mlccst_env.parallel_env(params={"dt": "fast"})
    path = toml(tmp_path, old='name = "t"', new='name = "t"\ndt = "fast"')
    with pytest.raises(ScenarioError, match="dt: .*got 'fast'"):
        load_scenario(path)
    path = toml(tmp_path, old="[[subgroups]]", new='[params]\ndt = "fast"\n[[subgroups]]',
                name="p.toml")
    with pytest.raises(ScenarioError, match=r"\[params\]: .*dt must be a finite number > 0, "
                                            r"got 'fast'"):
        load_scenario(path)
    line = one_line(capsys, ["rollout", "--steps", "2", "--param", "dt=fast"], tmp_path)
    assert "dt expects a float, got 'fast'" in line


# --- scenario files ----------------------------------------------------------------------
def test_latin1_file_is_named_not_a_traceback(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes(TOML.replace('"t"', '"caf\xe9"').encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"not UTF-8 text \(byte 0xe9 at offset 11\)"):
        load_scenario(path)
    line = one_line(capsys, ["rollout", "--steps", "2", "--scenario", str(path)], tmp_path)
    assert "latin1.toml" in line and "UTF-8" in line


@pytest.mark.parametrize("old, new, words", [
    ("start = [[-0.3, -0.3], [0.3, 0.3]]", "start = [[2.0, 2.0], [3.0, 3.0]]",
     r"subgroups\[0\].start \[\[2.0, 2.0\], \[3.0, 3.0\]\] does not overlap the workspace"),
    ('behavior = "rendezvous"', 'behavior = "circle"\nradius = 1e300',
     r"subgroups\[0\].radius = 1e\+300 m is larger than the workspace's diagonal"),
    ("site = [0.0, 0.0]", "site = [5.0, 0.0]", r"site \[5.0, 0.0\] is outside the workspace"),
    ("count = 3\nstart = [[-0.3, -0.3], [0.3, 0.3]]", "count = 100000",
     r"count = 100000: at most \d+ robots fit"),
    ("workspace = [[-1.0, -1.0], [1.0, 1.0]]", "workspace = [[1.0, 1.0], [-1.0, -1.0]]",
     "x1 > x0 and y1 > y0"),
    ("workspace = [[-1.0, -1.0], [1.0, 1.0]]", "workspace = [[-1e300, -1.0], [1.0, 1.0]]",
     "beyond"),
    ("[[subgroups]]", "[params]\nr_wall = 1.5\n[[subgroups]]", "shrunk by r_wall=1.5 m is empty"),
    ("count = 3", "count = true", r"subgroups\[0\].count must be an int >= 1, got True"),
    ("count = 3", "count = 0", r"subgroups\[0\].count must be an int >= 1, got 0"),
])
def test_scenario_files_that_cannot_run_are_refused(tmp_path, capsys, old, new, words):
    path = toml(tmp_path, old=old, new=new)
    with pytest.raises(ScenarioError, match=words):
        load_scenario(path)
    line = one_line(capsys, ["rollout", "--steps", "2", "--scenario", str(path)], tmp_path)
    assert str(path) in line


def test_scenarios_built_in_python_are_checked_too():
    sub = Subgroup(Behavior.RENDEZVOUS, np.zeros(2), 3)
    with pytest.raises(ScenarioError, match="x1 > x0"):  # inverted: every step was 'zero'
        Scenario("inv", np.array([[1.0, 1.0], [-1.0, -1.0]]), Obstacles.empty(), (sub,))
    sc = load_scenario("paper", num_robots=8)
    with pytest.raises(ScenarioError, match="r_wall"):
        sc.with_limits(r_wall=1.2)
    with pytest.raises(ScenarioError, match="radius"):
        scenario_from_dict({"workspace": [[0, 0], [1, 1]], "subgroups": [
            {"behavior": "circle", "site": [0.5, 0.5], "radius": float("inf"), "count": 3}]})


def test_more_robots_than_fit_fail_at_once_with_the_capacity():
    from mlccst_env.scenarios.spec import capacity

    # a hexagonal packing at spacing 1 in a 10 x 10 box holds ~ 2 A / sqrt 3 = 115 points
    assert 115 <= capacity(np.zeros(2), np.full(2, 10.0), 1.0) <= 140
    with pytest.raises(ScenarioError, match="at most"):
        load_scenario("paper", num_robots=100_000)


# --- team size ---------------------------------------------------------------------------
@pytest.mark.parametrize("scenario", ["paper", "scale"])
@pytest.mark.parametrize("n", [4, 5, 9, 12, 13, 17, 20, 26, 30, 37, 42])
def test_built_ins_take_any_team_of_four_or_more(scenario, n):
    sc = load_scenario(scenario, num_robots=n)
    assert sc.num_robots == n and sc.num_subgroups == 4
    assert all(g.count >= 1 for g in sc.subgroups)
    x = sc.sample_positions(np.random.default_rng(0))  # a valid, LOS-connected start
    assert sc.check_positions(x) is None


@pytest.mark.parametrize("n", [0, 3, -1, 2.0, "8", True])
def test_too_few_robots_say_the_minimum(n, tmp_path, capsys):
    for scenario in ("paper", "scale"):
        with pytest.raises(ScenarioError, match=">= 4"):
            mlccst_env.parallel_env(scenario=scenario, num_robots=n)
    if n == 3:
        line = one_line(capsys, ["rollout", "--steps", "2", "--num-robots", "3"], tmp_path)
        assert "num_robots must be an int >= 4 (one per subgroup), got 3" in line


def test_rollout_of_a_four_robot_scale_team(tmp_path, capsys):
    assert main(["rollout", "--scenario", "scale", "--num-robots", "4", "--steps", "3",
                 "--no-animation", "--quiet", "--out", str(tmp_path / "r")]) == 0
    assert "N=4" in capsys.readouterr().out


# --- seeds and penalties -----------------------------------------------------------------
BAD_SEEDS = [-1, 1.5, "abc", True, np.float64(2.0)]


@pytest.mark.parametrize("seed", BAD_SEEDS)
def test_bad_reset_seeds_are_refused_by_every_view(seed):
    msg = "seed must be None or an integer >= 0"
    with pytest.raises(ConfigError, match=msg):
        mlccst_env.parallel_env(num_robots=8).reset(seed=seed)
    with pytest.raises(ConfigError, match=msg):
        MLCCSTShield(mlccst_env.parallel_env(num_robots=8)).reset(seed=seed)
    with pytest.raises(ConfigError, match=msg):
        mlccst_env.env(num_robots=8).reset(seed=seed)
    for shield in (None, "mlccst"):
        with pytest.raises(ConfigError, match=msg):
            gymnasium.make("mlccst_env/LOSCoordination-v2", num_robots=8,
                           shield=shield).reset(seed=seed)


def test_good_seeds_still_work():
    env = mlccst_env.parallel_env(num_robots=8)
    a = env.reset(seed=np.int64(3))[0]["robot_0"]
    b = env.reset(seed=3)[0]["robot_0"]
    np.testing.assert_array_equal(a, b)
    env.reset(seed=2**64)  # any size of integer, as numpy takes it


@pytest.mark.parametrize("penalty", [float("nan"), float("inf"), -1.0, "high", None])
def test_disconnect_penalty_must_be_a_finite_number(penalty):
    with pytest.raises(ConfigError, match="disconnect_penalty must be a finite number >= 0"):
        mlccst_env.parallel_env(num_robots=8, disconnect_penalty=penalty)


def test_a_valid_penalty_gives_finite_rewards():
    env = mlccst_env.parallel_env(num_robots=8, disconnect_penalty=2.0)
    env.reset(seed=0)
    _, rew, *_ = env.step({a: np.array([1.0, -1.0]) for a in env.agents})
    assert np.all(np.isfinite(list(rew.values())))


def test_every_error_here_is_an_mlccst_error():
    for exc in (ConfigError, ScenarioError):
        assert issubclass(exc, MLCCSTError)


# --- the rest of the reliability review's items 5-6 (issue 13) ---------------------------
@pytest.mark.parametrize("knob, value, words", [
    ("slack_weight", 0, "slack_weight must be a finite number > 0, got 0"),
    ("slack_weight", -1.0, "slack_weight must be a finite number > 0, got -1.0"),
    ("prune", "no", "prune must be true or false, got 'no'"),
    ("gamma", float("nan"), "gamma must be a finite number"),
])
def test_bad_shield_knobs_are_refused(knob, value, words):
    with pytest.raises(ConfigError, match=words):
        MLCCSTShield(mlccst_env.parallel_env(num_robots=8), **{knob: value})


@pytest.mark.parametrize("n", [0, 3])
def test_too_few_robots_says_how_many_are_needed(n):
    with pytest.raises(ScenarioError, match=f"num_robots must be an int >= 4 .*got {n}"):
        mlccst_env.parallel_env(num_robots=n)


def test_shielded_step_before_reset_or_after_the_end_is_refused_without_filtering():
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=1))
    with pytest.raises(MLCCSTError, match=r"step\(\) called before reset\(\)"):
        env.step({})
    env.reset(seed=0)
    actions = {a: np.zeros(2) for a in env.possible_agents}
    env.step(actions)
    steps = env.stats.steps
    with pytest.raises(MLCCSTError, match="the episode is over"):
        env.step(actions)
    assert env.stats.steps == steps and env.last_report is not None  # the filter did not run


def test_the_smallest_paper_team_runs_in_every_command(tmp_path):
    """docs: N >= 4 for paper and scale (one robot per subgroup); N = 4 runs everywhere."""
    assert main(["rollout", "--num-robots", "4", "--steps", "3", "--no-animation",
                 "--out", str(tmp_path / "r"), "--quiet"]) == 0
    assert main(["scale", "--sizes", "4", "--trials", "1", "--steps", "3",
                 "--methods", "mlccst", "--out", str(tmp_path / "s"), "--quiet"]) == 0
