"""A new user's common mistakes (an audit of about 330 calls, 2026-12-24): each gets one clear
error naming what is wrong and what to pass instead, never a traceback from numpy, numba,
scipy or stable-baselines3, and never lost files."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import mlccst_env
from mlccst_env.agents import RandomPolicy, TaskPolicy, ZeroPolicy
from mlccst_env.cli import main
from mlccst_env.errors import ConfigError, InputError, ScenarioError
from mlccst_env.geometry import Obstacles, box
from mlccst_env.scenarios import Behavior, Scenario, Subgroup, load_scenario
from mlccst_env.shield import MLCCSTFilter
from mlccst_env.world import World
from mlccst_env.wrappers import MLCCSTShield

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "ppo_mlccst_n8"


def _one_line(capsys, args) -> str:
    rc = main(args)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 1 and len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --- the shield wrapper --------------------------------------------------------------------
def _not_envs():
    import gymnasium

    from mlccst_env.envs.los_coordination import LOSCoordinationEnv
    return [(None, "NoneType"), ("paper", "str 'paper'"),
            (mlccst_env.env(num_robots=8), "an AEC env"),
            (LOSCoordinationEnv, "the class LOSCoordinationEnv"),
            (gymnasium.make("mlccst_env/LOSCoordination-v2"), "shield='mlccst'")]


def test_the_shield_names_what_it_was_given_instead_of_a_parallel_env():
    for env, words in _not_envs():
        with pytest.raises(ConfigError, match="wraps a los_coordination parallel env") as info:
            MLCCSTShield(env)
        assert words in str(info.value)
    MLCCSTShield(mlccst_env.parallel_env(num_robots=8))  # the right thing still wraps


@pytest.mark.parametrize("u, words", [
    (np.zeros((3, 2)), r"shape \(8, 2\), got \(3, 2\)"),
    (np.zeros(16), r"shape \(8, 2\), got \(16,\)"),
    (np.full((8, 2), np.nan), "non-finite"),
])
def test_step_array_checks_the_nominal_velocity(u, words):
    shield = MLCCSTShield(mlccst_env.parallel_env(num_robots=8))
    shield.reset(seed=0)
    with pytest.raises(InputError, match=words):
        shield.step_array(u)
    obs, rew, trunc, rep = shield.step_array([[0, 0]] * 8)  # a list, ints: read as floats
    assert obs.shape[0] == 8 and np.isfinite(rew).all() and rep is not None


def test_velocity_to_action_takes_an_array_not_a_dict():
    env = mlccst_env.parallel_env(num_robots=8)
    env.reset(seed=0)
    with pytest.raises(InputError, match="not a dict"):
        env.velocity_to_action({"robot_0": np.zeros(2)})
    with pytest.raises(InputError, match="non-finite"):
        env.velocity_to_action(np.full((8, 2), np.inf))
    assert len(env.velocity_to_action(np.zeros((8, 2)))) == 8


def test_neighbours_true_is_not_read_as_one():
    with pytest.raises(ConfigError, match="neighbours must be an int >= 0, got True"):
        mlccst_env.parallel_env(num_robots=8, neighbours=True)


# --- scenarios built in Python -------------------------------------------------------------
def _sub(**kw):
    base = dict(behavior=Behavior.RENDEZVOUS, site=np.zeros(2), count=2)
    return Subgroup(**{**base, **kw})


@pytest.mark.parametrize("kw, words", [
    (dict(positions=[[0.0, 0.0], [np.nan, 0.1]]), "positions has non-finite"),
    (dict(positions=np.zeros((2, 3))), r"positions must have shape \(2, 2\), got \(2, 3\)"),
    (dict(count=3, positions=[[0.0, 0.0], [0.1, 0.0]]), "count = 3 but 2 start positions"),
    (dict(site=[0.0]), r"site must have shape \(2\)"),
    (dict(site="origin"), "site must be a numeric array"),
    (dict(behavior=Behavior.CIRCLE, radius="0.2"), "finite radius > 0"),
    (dict(behavior=Behavior.CIRCLE, radius=float("nan")), "finite radius > 0"),
    (dict(radius=0.3), "a rendezvous subgroup takes no radius"),
])
def test_a_subgroup_names_its_bad_field(kw, words):
    with pytest.raises(ScenarioError, match=words):
        _sub(**kw)


@pytest.mark.parametrize("kw, words", [
    (dict(obstacles=[box([0.2, 0.2], [0.4, 0.4])]), "obstacles must be an Obstacles"),
    (dict(obstacles=None), "obstacles must be an Obstacles"),
    (dict(subgroups=({"behavior": "rendezvous"},)), r"tuple of Subgroup, got \['dict'\]"),
    (dict(max_tries=0), "max_tries must be an int >= 1"),
    (dict(jitter=-1.0), "jitter must be a finite number >= 0"),
])
def test_a_scenario_names_its_bad_field(kw, words):
    base = dict(name="t", workspace=[[-1.0, -1.0], [1.0, 1.0]], obstacles=Obstacles.empty(),
                subgroups=(_sub(),))
    with pytest.raises(ScenarioError, match=words):
        Scenario(**{**base, **kw})
    sc = Scenario(**{**base, "subgroups": [_sub()]})  # a list is taken as the tuple
    assert isinstance(sc.subgroups, tuple) and sc.num_robots == 2


def test_one_polygon_not_in_a_list_says_so():
    with pytest.raises(InputError, match=r"a list of polygons.*pass \[vertices\]"):
        Obstacles.from_polygons(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]))


def test_a_directory_is_not_a_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="is a directory, not a TOML file"):
        load_scenario(str(tmp_path))


# --- policies, the world, the filter -------------------------------------------------------
def test_policies_name_a_wrong_scenario_or_world():
    env = mlccst_env.parallel_env(num_robots=8)
    for wrong in (env, "paper"):
        with pytest.raises(InputError, match="takes a Scenario"):
            TaskPolicy(wrong)
    policy = TaskPolicy(env.scenario)
    for world in (None, env):  # before reset(): env.world is None
        with pytest.raises(InputError, match=r"needs a World \(env.unwrapped.world"):
            policy.team_action(world)
    from mlccst_env.agents import EscapePolicy
    with pytest.raises(InputError, match="needs a World"):
        EscapePolicy(env.scenario).team_action(None)
    with pytest.raises(InputError, match="needs a World"):
        ZeroPolicy(env.scenario).team_action(None)
    with pytest.raises(ConfigError, match="RandomPolicy: seed must be"):
        RandomPolicy(env.scenario, seed=-1)
    env.reset(seed=0)
    assert policy.team_action(env.world).shape == (8, 2)


def test_world_headings_and_filter_inputs_are_named():
    sc = load_scenario("paper", num_robots=8)
    x = sc.sample_positions(np.random.default_rng(0))
    with pytest.raises(InputError, match=r"headings must have shape \(8,\), got \(3,\)"):
        World(sc, x, headings=np.zeros(3))
    with pytest.raises(InputError, match="takes a Scenario or a scenario name"):
        MLCCSTFilter.from_scenario(3)
    by_name = MLCCSTFilter.from_scenario("paper")  # a built-in's name, at its default size
    assert np.array_equal(by_name.groups, load_scenario("paper").groups)
    with pytest.raises(InputError, match="x1 > x0"):
        MLCCSTFilter(sc.obstacles, sc.groups, workspace=[[1.0, 1.0], [-1.0, -1.0]])
    free = MLCCSTFilter(None, sc.groups)  # None: a free workspace
    assert free.obstacles.polygons() == []
    with pytest.raises(InputError, match=r"a list of \(V, 2\) vertex arrays, got int"):
        MLCCSTFilter(3, sc.groups)


# --- the TorchRL env -----------------------------------------------------------------------
def test_torchrl_actions_and_episode_lengths_are_named():
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    from mlccst_env.torchrl import LOSCoordinationEnv

    for lengths, words in ((10, "a \\(lo, hi\\) pair"), (("a", "b"), r"episode_lengths\[0\]")):
        with pytest.raises(ConfigError, match=words):
            LOSCoordinationEnv(num_envs=2, num_robots=8, episode_lengths=lengths)
    env = LOSCoordinationEnv(num_envs=2, num_robots=8)
    td = env.reset()
    td.set(("robot", "action"), torch.zeros(2, 8, 3))
    with pytest.raises(InputError, match=r"must have shape \(2, 8, 2\), got \(2, 8, 3\)"):
        env.step(td)
    td = env.reset()
    td.set(("agents", "action"), torch.zeros(2, 8, 2))
    with pytest.raises(InputError, match=r"no \('robot', 'action'\); this env's action keys"):
        env.step(td)


# --- runs on disk --------------------------------------------------------------------------
def test_a_summary_without_its_config_is_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "train_summary.json").write_text('{"timesteps": 5}')
    line = _one_line(capsys, ["eval", str(run)])
    assert "has no 'config'" in line and "not written by mlccst train" in line


def test_a_garbage_model_file_is_one_line(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(SHIPPED / "train_summary.json", run / "train_summary.json")
    (run / "final_model.zip").write_bytes(b"not a zip")
    line = _one_line(capsys, ["eval", str(run), "--seeds", "1", "--no-progress",
                              "--no-animation", "--out", str(tmp_path / "ev")])
    assert "is not a saved stable-baselines3 PPO model" in line, line
    assert json.loads((run / "train_summary.json").read_text())["config"]  # untouched


def test_an_out_below_a_file_names_the_file(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    line = _one_line(capsys, ["rollout", "--num-robots", "6", "--steps", "3", "--no-animation",
                              "--quiet", "--out", str(tmp_path / "notes.txt" / "run")])
    assert "notes.txt is a file, not a directory" in line
    assert (tmp_path / "notes.txt").read_text() == "mine"



def test_an_unknown_env_keyword_says_what_was_meant():
    import gymnasium

    for make in (mlccst_env.parallel_env, mlccst_env.env,
                 lambda **kw: gymnasium.make("mlccst_env/LOSCoordination-v2", **kw)):
        with pytest.raises(ConfigError, match="unknown keyword argument 'num_robot'; did you "
                                              "mean 'num_robots'"):
            make(num_robot=8)
    gym_env = gymnasium.make("mlccst_env/LOSCoordination-v2", shield="mlccst", num_robots=8)
    assert gym_env.unwrapped.num_robots == 8  # its own keywords still pass
    pytest.importorskip("torchrl")
    from mlccst_env.torchrl import LOSCoordinationEnv

    with pytest.raises(ConfigError, match="did you mean 'num_envs'"):
        LOSCoordinationEnv(num_env=2)
    with pytest.raises(ConfigError, match="did you mean 'scenario'"):
        LOSCoordinationEnv(num_envs=2, scenaro="paper")


def test_a_done_aec_agent_stepped_with_an_action_is_named():
    ae = mlccst_env.env(num_robots=8, max_cycles=2)
    ae.reset(seed=0)
    for agent in ae.agent_iter():
        *_, term, trunc, _ = ae.last()
        if term or trunc:
            with pytest.raises(InputError, match=f"{agent} is done .*step\\(None\\)"):
                ae.step(np.zeros(2))
            ae.step(None)  # the converter's state is unchanged: None still goes through
        else:
            ae.step(np.zeros(2))
    assert not ae.agents


# --- the second audit: training, evaluation, experiments, vector envs ---------------------
def test_training_evaluate_is_callable_whichever_import_came_first(tmp_path):
    import importlib

    import mlccst_env.training as T

    module = importlib.import_module("mlccst_env.training.evaluate")  # binds T.evaluate to it
    from mlccst_env.training import evaluate

    assert evaluate is module is T.evaluate and callable(evaluate)
    assert evaluate.format_table is module.format_table  # still the module, as before
    with pytest.raises(InputError, match="does not exist"):  # called: the function runs
        evaluate(tmp_path / "missing")


@pytest.mark.parametrize("kw, words", [
    (dict(horizons=[0, 5]), r"horizons\[0\] must be an integer >= 1"),
    (dict(horizons=5), "horizons must be a list"),
    (dict(seeds=[]), "at least one seed"),
    (dict(seeds=["a"]), r"seeds\[0\] must be an integer"),
    (dict(seeds=[1.7]), r"seeds\[0\] must be an integer"),
    (dict(num_robots=0), "num_robots must be an integer >= 1"),
    (dict(confidence=2.0), "confidence"),
    (dict(baselines=None), "baselines must be a list"),
])
def test_evaluate_names_a_bad_argument_before_any_rollout(kw, words):
    from mlccst_env.training import evaluate

    with pytest.raises(ConfigError, match=words):
        evaluate(SHIPPED, **kw)


def test_an_exported_map_loads_at_its_own_size(tmp_path):
    from mlccst_env.scenarios import write_scenario
    from mlccst_env.scenarios.generate import generate

    sc = generate(3, num_robots=8)
    path = write_scenario(sc, tmp_path / "m.toml")
    assert load_scenario(str(path), num_robots=8).num_robots == 8  # was: "cannot be changed"
    env = mlccst_env.parallel_env(scenario=str(path), num_robots=8)
    env.reset(seed=0)
    with pytest.raises(ScenarioError, match="explicit start positions for 8 robots; "
                                            "num_robots=10"):
        load_scenario(str(path), num_robots=10)


def test_rollout_names_a_policy_without_the_call_shape():
    from mlccst_env.experiments import RolloutConfig, run_rollout

    cfg = RolloutConfig(num_robots=6, steps=3, animation=False)
    with pytest.raises(ConfigError, match="team_action\\(world\\).*or predict"):
        run_rollout(cfg, policy="escape", out_dir=None, progress=False)
    with pytest.raises(ConfigError, match="takes a RolloutConfig"):
        run_rollout(cfg.to_dict(), out_dir=None, progress=False)

    class Bare:
        def __init__(self, out):
            self.out = out

        def predict(self, obs, deterministic=True):
            return self.out

    for out, words in ((np.zeros((6, 2)), r"must return \(actions, state\)"),
                       ((np.zeros((3, 2)), None), r"shape \(3, 2\) for 6 observations")):
        with pytest.raises(InputError, match=words):
            run_rollout(cfg, policy=Bare(out), out_dir=None, progress=False)
    assert run_rollout(cfg, policy=Bare((np.zeros((6, 2)), None)), out_dir=None,
                       progress=False).records


def test_compare_and_scale_take_one_method_by_name(tmp_path):
    from mlccst_env.experiments import RolloutConfig, run_compare
    from mlccst_env.experiments.scale import make_specs

    res = run_compare(RolloutConfig(num_robots=6, steps=2, animation=False), methods="mccst",
                      out_dir=None, progress=False)
    assert list(res.results) == ["mccst"]
    assert {s.method for s in make_specs([6], 1, "mlccst", steps=2)} == {"mlccst"}
    with pytest.raises(ConfigError, match="sizes must be integers"):
        make_specs([8.7], 1, ["mlccst"], steps=2)


def test_maps_name_their_bad_arguments(tmp_path):
    from mlccst_env.experiments.maps import run_maps

    for args, words in (((3, tmp_path / "g"), "seeds must be a list"),
                        (([0], None), "out_dir must name a directory")):
        with pytest.raises(ConfigError, match=words):
            run_maps(*args)
    with pytest.raises(ConfigError, match="generator must be a MapGenerator"):
        run_maps([0], tmp_path / "g", generator="x")


def test_training_inputs_are_named(tmp_path):
    pytest.importorskip("stable_baselines3")
    from mlccst_env.training import TrainConfig, train
    from mlccst_env.training.adapter import make_vec_env

    with pytest.raises(ConfigError, match="net_arch must be layer sizes, got '64'"):
        TrainConfig(net_arch="64")
    with pytest.raises(ConfigError, match="learning_rate"):
        TrainConfig(learning_rate=0)
    for bad in ({"num_robots": 8}, None, "ppo"):
        with pytest.raises(ConfigError, match="train takes a TrainConfig"):
            train(bad)
    with pytest.raises(ConfigError, match="make_vec_env takes a TrainConfig"):
        make_vec_env({"num_robots": 8})
    with pytest.raises(ConfigError, match="BaseCallback objects, got \\['int'\\]"):
        train(TrainConfig(num_robots=4, timesteps=64), callbacks=[1])


def _unfinished_run(tmp_path, config, checkpoint: bytes, state: str):
    """An interrupted run's partial directory (its owner dead) with one checkpoint."""
    out = tmp_path / "run"
    part = tmp_path / ".run.mlccst-train-20261224T000000Z-00000000.partial"
    (part / "checkpoints").mkdir(parents=True)
    (part / "train_state.json").write_text(json.dumps(
        {"run_id": "20261224T000000Z-00000000", "pid": 2**22 + 12345,
         "config": config.to_dict()}))
    (part / "checkpoints" / "ppo_64_steps.zip").write_bytes(checkpoint)
    (part / "checkpoints" / "state_64.json").write_text(state)
    return out, part


def test_resume_from_a_damaged_checkpoint_names_it(tmp_path):
    pytest.importorskip("stable_baselines3")
    from mlccst_env.training import TrainConfig, train

    cfg = TrainConfig(num_robots=4, max_cycles=20, timesteps=128, n_steps=32, batch_size=64,
                      n_envs=1, progress=False, checkpoint_freq=64)
    out, part = _unfinished_run(tmp_path, cfg, b"PK\x03\x04 truncated", "{}")
    with pytest.raises(InputError, match="cannot resume from checkpoint .*ppo_64_steps.zip.*"
                                         "delete it and state_64.json"):
        train(cfg, out_dir=out, resume=True)
    assert (part / "checkpoints" / "ppo_64_steps.zip").exists()  # nothing deleted for them
    (part / "train_state.json").write_text(json.dumps({"pid": 2**22 + 12345}))
    with pytest.raises(ConfigError, match="train_state.json is damaged"):
        train(cfg, out_dir=out, resume=True)


def test_a_closed_vec_env_and_bad_vec_actions_are_named():
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("supersuit")
    from mlccst_env.training import TrainConfig
    from mlccst_env.training.adapter import make_vec_env

    vec = make_vec_env(TrainConfig(num_robots=4, n_envs=2, num_cpus=0))
    with pytest.raises(ConfigError, match="seed must be None or an integer >= 0"):
        vec.seed(-1)
    vec.reset()
    with pytest.raises(InputError, match=r"shape \(8, action_dim\).*got \(4, 2\)"):
        vec.step(np.zeros((4, 2)))
    obs, rew, done, infos = vec.step(np.zeros((8, 2)))
    assert obs.shape[0] == 8 and len(infos) == 8
    vec.close()
    vec.close()  # twice: fine
    with pytest.raises(InputError, match="closed"):
        vec.step(np.zeros((8, 2)))
    with pytest.raises(InputError, match="closed"):
        vec.reset()


def test_a_damaged_unfinished_run_says_overwrite_gets_past_it(tmp_path):
    pytest.importorskip("stable_baselines3")
    from mlccst_env.experiments.outputs import RunDirError
    from mlccst_env.training import TrainConfig, train

    cfg = TrainConfig(num_robots=4, max_cycles=20, timesteps=64, n_steps=32, batch_size=64,
                      n_envs=1, progress=False, checkpoint_freq=0)
    out, part = _unfinished_run(tmp_path, cfg, b"", "{}")
    (part / "train_state.json").write_text('{"run_id": "2026')  # cut short
    with pytest.raises(RunDirError, match="state is damaged .*--overwrite discards it"):
        train(cfg, out_dir=out)
    assert part.exists()  # nothing discarded without --overwrite


# --- the third audit: exported policies, RLlib options, a stop before the first checkpoint
EXPORTED = Path(__file__).resolve().parents[1] / "models" / "mappo_escape_n8"


def _exported_copy(tmp_path, spec_change=None, weights: bytes | None = None) -> Path:
    d = tmp_path / "exp"
    d.mkdir(exist_ok=True)
    spec = json.loads((EXPORTED / "policy.json").read_text())
    if spec_change:
        spec.update(spec_change)
    (d / "policy.json").write_text(json.dumps(spec))
    if weights is None:
        shutil.copy(EXPORTED / "policy.pt", d / "policy.pt")
    else:
        (d / "policy.pt").write_bytes(weights)
    return d / "policy.json"


def test_an_exported_policy_names_a_damaged_file_and_a_wrong_observation(tmp_path):
    pytest.importorskip("torch")
    from mlccst_env.training.policy import ExportedPolicy

    good = ExportedPolicy(_exported_copy(tmp_path))
    with pytest.raises(InputError, match=r"shape \(73,\) or \(B, 73\), got \(146,\)"):
        good.predict(np.zeros(146))  # two robots' observations in one row: one was lost
    assert good.predict(np.zeros((2, 73)))[0].shape == (2, 2)
    for blob in (b"", b"garbage", (EXPORTED / "policy.pt").read_bytes()[:200]):
        with pytest.raises(InputError, match="policy.pt is not the weights policy.json"):
            ExportedPolicy(_exported_copy(tmp_path, weights=blob))
    for change, words in (({"hidden_sizes": "64"}, "hidden_sizes must be a list"),
                          ({"hidden_sizes": [32]}, "is not the weights"),
                          ({"action_low": 1.0, "action_high": -1.0}, "must be below"),
                          ({"action_low": "a"}, "malformed"),
                          ({"route": {"slice": [0, 2], "modules": ["s0", "s1"]}},
                           "route names modules")):
        with pytest.raises(InputError, match=words):
            ExportedPolicy(_exported_copy(tmp_path, change))
    (tmp_path / "exp" / "policy.json").write_text("[]")
    with pytest.raises(InputError, match="a JSON list, not an object"):
        ExportedPolicy(tmp_path / "exp" / "policy.json")


def test_rllib_options_name_a_bad_address():
    from mlccst_env.training.rllib_backend import RLlibOptions

    for address in (6379, ["h:1"], " "):
        with pytest.raises(ConfigError, match="address must be 'HOST:PORT', 'auto' or None"):
            RLlibOptions(address=address)
    assert RLlibOptions(address="auto").address == "auto"


def test_a_stop_before_the_first_checkpoint_says_resume_starts_again(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from mlccst_env.cli.training import _stopped
    from mlccst_env.training import TrainConfig

    out, part = _unfinished_run(tmp_path, TrainConfig(num_robots=4), b"", "{}")
    for f in (part / "checkpoints").iterdir():
        f.unlink()
    _stopped(out)
    assert "before the run's first checkpoint" in capsys.readouterr().err
    (part / "checkpoints" / "ppo_64_steps.zip").write_bytes(b"x")
    (part / "checkpoints" / "state_64.json").write_text("{}")
    _stopped(out)
    assert "last checkpoint is kept" in capsys.readouterr().err
