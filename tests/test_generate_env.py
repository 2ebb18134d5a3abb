"""A new generated map per episode: the PettingZoo env, the shield, the Gymnasium view, the
experiments and the command line on ``scenario="random"`` / ``"random:SEED"``."""

import json

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import mlccst_env
from mlccst_env.agents import TaskPolicy
from mlccst_env.cli import main
from mlccst_env.errors import ConfigError, ScenarioError
from mlccst_env.scenarios import MapGenerator, generate, load_scenario, scenario_to_toml
from mlccst_env.wrappers import MLCCSTShield


def _env(**kw):
    return mlccst_env.parallel_env(**{"scenario": "random", "num_robots": 8, **kw})


def test_pettingzoo_api_and_seeding_with_a_map_per_episode():
    parallel_api_test(_env(max_cycles=40), num_cycles=50)
    parallel_seed_test(lambda: _env(max_cycles=30))
    parallel_seed_test(lambda: MLCCSTShield(_env(max_cycles=20), method="mlccst"))


def test_reset_seed_is_the_map_seed_and_unseeded_resets_draw_new_maps():
    env = _env(max_cycles=5)
    env.reset(seed=3)
    assert env.map_seed == 3 and env.scenario.name == "random:3"
    assert scenario_to_toml(env.scenario) == scenario_to_toml(generate(3, num_robots=8))
    x3 = env.world.positions.copy()
    seen = {env.map_seed}
    for _ in range(3):
        env.reset()
        seen.add(env.map_seed)
    assert len(seen) == 4  # a new map every time
    env.reset(seed=3)  # back to map 3, the same start
    assert env.map_seed == 3 and np.array_equal(env.world.positions, x3)
    other = _env(max_cycles=5)
    other.reset(seed=3)
    for _ in range(3):
        other.reset()
    env.reset(seed=3)
    for _ in range(3):
        env.reset()
    assert env.map_seed == other.map_seed  # the drawn seeds follow the reset seed


def test_spaces_do_not_depend_on_the_map():
    env = _env(max_cycles=5)
    a = env.observation_space("robot_0")
    spaces = (a.low.copy(), a.high.copy(), env.state_space.low.copy())
    groups = env.subgroup_map()
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        assert env.observation_space("robot_0") is a
        assert np.array_equal(a.low, spaces[0]) and np.array_equal(a.high, spaces[1])
        assert np.array_equal(env.state_space.low, spaces[2])
        assert env.subgroup_map() == groups
        assert all(a.contains(o) for o in obs.values())


def test_fixed_map_keeps_its_obstacles_and_the_shield_follows_new_maps():
    fixed = _env(scenario="random:5", max_cycles=5)
    fixed.reset(seed=0)
    first = fixed.scenario
    fixed.reset(seed=1)
    assert fixed.scenario is first and fixed.maps is None and fixed.map_seed is None
    env = MLCCSTShield(_env(max_cycles=30), method="mlccst")
    base = env.unwrapped
    for seed in (0, 1):
        env.reset(seed=seed)
        assert env.filter.obstacles is base.scenario.obstacles  # rebuilt for the new map
        policy = TaskPolicy(base.scenario)
        while env.agents:
            env.step(base.velocity_to_action(policy.team_action(base.world)))
    assert env.stats.collisions == 0 and env.stats.disconnections == 0
    assert env.stats.steps == 60


def test_scripted_block_and_policy_follow_the_map():
    env = _env(max_cycles=5, scripted=True,
               scenario=MapGenerator(num_robots=8, behaviors="random"))
    policy = TaskPolicy(env.scenario)
    kinds = set()
    for seed in range(6):
        env.reset(seed=seed)
        rz = tuple(g.behavior.value for g in env.scenario.subgroups)
        kinds.add(rz)
        want = TaskPolicy(env.scenario).team_action(env.world)  # built for this map
        assert np.allclose(policy.team_action(env.world), want)  # one policy, any map
        assert np.allclose(env.scripted_command, want / env.limits.u_max, atol=1e-6)
    assert len(kinds) > 1


def test_generator_knobs_and_limits_reach_the_env():
    env = mlccst_env.parallel_env(scenario=MapGenerator(num_robots=12, num_subgroups=3,
                                                        size=(4.0, 2.5)),
                                  num_robots=9, params={"r_comm": 0.6})
    env.reset(seed=2)
    assert env.scenario.num_robots == 9 and env.scenario.num_subgroups == 3
    assert env.limits.r_comm == env.scenario.limits.r_comm == 0.6
    assert np.allclose(env.scenario.workspace, [[-2.0, -1.25], [2.0, 1.25]])
    with pytest.raises(ConfigError, match="num_robots must be an integer >= 4"):
        mlccst_env.parallel_env(scenario="random", num_robots=2)
    with pytest.raises(ScenarioError, match="random:SEED"):
        mlccst_env.parallel_env(scenario="random:-1")


def test_gymnasium_view_draws_a_map_per_episode():
    import gymnasium

    env = gymnasium.make("mlccst_env/LOSCoordination-v2", scenario="random", num_robots=8,
                         shield="mlccst", max_cycles=10)
    core = env.unwrapped
    names = set()
    for seed in (0, 1, None):
        obs, _ = env.reset(seed=seed)
        names.add(core.scenario.name)
        assert core.shield.filter.obstacles is core.scenario.obstacles
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(env.action_space.sample())
    assert {"random:0", "random:1"} <= names and len(names) == 3
    env.close()


def test_rollout_and_scale_on_generated_maps(tmp_path):
    from mlccst_env.experiments import RolloutConfig, run_rollout, run_scale

    res = run_rollout(RolloutConfig(scenario="random", num_robots=8, steps=20, seed=4,
                                    animation=False), progress=False)
    assert res.summary["scenario_name"] == "random:4"
    same = run_rollout(RolloutConfig(scenario="random:4", num_robots=8, steps=20, seed=4,
                                     animation=False), progress=False)
    def figures(records):
        return [{k: v for k, v in r.items() if k != "filter_ms"} for r in records]

    assert figures(res.records) == figures(same.records)
    sweep = run_scale([8], 2, ["mlccst"], "random", 10, progress=False, workers=1,
                      backend="serial", figure=False)
    assert [r["status"] for r in sweep.rows] == ["ok", "ok"]


def test_cli_on_generated_maps(tmp_path, capsys):
    assert main(["rollout", "--scenario", "random:2", "--num-robots", "8", "--steps", "10",
                 "--no-animation", "--quiet", "--out", str(tmp_path / "r")]) == 0
    assert main(["compare", "--scenario", "random", "--seed", "3", "--num-robots", "8",
                 "--steps", "5", "--no-animation", "--quiet", "--methods", "mlccst", "mccst",
                 "--out", str(tmp_path / "c")]) == 0
    out = tmp_path / "maps"
    assert main(["maps", "--seeds", "0:3", "--num-robots", "8", "--export", "--quiet",
                 "--out", str(out)]) == 0
    assert (out / "maps.png").stat().st_size > 0 and (out / "maps.json").exists()
    for s in range(3):
        back = load_scenario(out / f"random_{s}.toml")
        assert scenario_to_toml(back) == scenario_to_toml(generate(s, num_robots=8))
    assert "3 maps" in capsys.readouterr().out
    assert main(["maps", "--seeds", "a:b", "--out", str(out)]) == 1
    assert main(["maps", "--obstacles", "1", "2", "3", "--out", str(out)]) == 1
    assert main(["maps", "--param", "gamma=5", "--out", str(out)]) == 1
    assert main(["rollout", "--scenario", "random:x", "--out", str(tmp_path / "x")]) == 1
    err = capsys.readouterr().err
    assert "--seeds expects LO:HI" in err and "--obstacles takes a count or LO HI" in err
    assert "maps take world limits only" in err and "'random:SEED' needs an integer" in err


def test_maps_takes_one_obstacle_count_and_names_the_limit(tmp_path, capsys):
    out = tmp_path / "one"
    assert main(["maps", "--seeds", "0:2", "--obstacles", "5", "--num-robots", "8", "--quiet",
                 "--out", str(out)]) == 0
    maps = json.loads((out / "maps.json").read_text())["maps"]
    assert [m["obstacles"] for m in maps] == [5, 5]
    assert main(["maps", "--obstacles", "100", "--quiet", "--out", str(tmp_path / "many")]) == 1
    assert "generate.obstacles must be an integer >= 0 and <= 64, got 100" in \
        capsys.readouterr().err


def test_maps_keeps_the_run_directory_contract(tmp_path, capsys):
    """``maps --out`` as ``train`` / ``rollout``: a used one is refused without --overwrite,
    the gallery is swapped in complete (no map file of the earlier one stays beside the new
    ones) and run.json lists every file."""
    from mlccst_env.experiments import verify_run

    out = tmp_path / "maps"
    args = ["maps", "--num-robots", "8", "--export", "--quiet", "--out", str(out)]
    assert main([*args, "--seeds", "0:2"]) == 0
    man = verify_run(out)
    assert man["kind"] == "maps"
    assert sorted(man["files"]) == ["maps.json", "maps.png", "random_0.toml", "random_1.toml"]
    assert json.loads((out / "maps.json").read_text())["run_id"] == man["run_id"]
    before = (out / "maps.json").read_bytes()
    assert main([*args, "--seeds", "5"]) == 1
    assert f"--out {out} holds a maps run" in capsys.readouterr().err
    assert (out / "maps.json").read_bytes() == before
    assert main([*args, "--seeds", "5", "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["maps.json", "maps.png", "random_5.toml",
                                                     "run.json"]
    assert verify_run(out)["run_id"] != man["run_id"]
    assert [p.name for p in tmp_path.iterdir()] == ["maps"]  # no staging directory left
    assert main(["maps", "--columns", "0", "--quiet", "--out", str(tmp_path / "c")]) == 1
    assert "columns must be an integer >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_the_gallery_has_a_legend_of_its_marks():
    from mlccst_env.experiments.maps import LEGEND, gallery_figure

    fig = gallery_figure([MapGenerator(num_robots=8).draw(0)])
    try:
        assert [t.get_text() for t in fig.legends[0].get_texts()] == list(LEGEND) == [
            "obstacle", "start", "task site", "circle task region", "task configuration",
            "its LOS links"]
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_batched_torchrl_env_takes_a_map_per_episode():
    pytest.importorskip("torchrl")
    from mlccst_env.torchrl import LOSCoordinationEnv

    env = LOSCoordinationEnv(num_envs=2, num_robots=8, scenario="random", max_cycles=5)
    env.set_seed(10)
    env.reset()
    names = [c.unwrapped.scenario.name for c in env.copies]
    assert names == ["random:10", "random:11"]
    for c in env.copies:
        assert c.filter.obstacles is c.unwrapped.scenario.obstacles
    td = env.rollout(12, break_when_any_done=False)  # two episodes: new maps at the reset
    assert td.batch_size[:2] == (2, 12)
    assert [c.unwrapped.scenario.name for c in env.copies] != names
    env.close()
