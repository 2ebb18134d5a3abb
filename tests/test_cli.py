"""The mlccst command line: files written, rerun from summary.json, one-line errors."""

import json
import subprocess
import sys

import pytest

from mlccst_env.cli import main
from mlccst_env.experiments import read_csv


def run_module(*args):
    return subprocess.run([sys.executable, "-m", "mlccst_env", *args], capture_output=True,
                          text=True, timeout=120)


def test_rollout_command_and_rerun_from_summary(tmp_path, capsys):
    out = tmp_path / "a"
    rc = main(["rollout", "--num-robots", "6", "--steps", "12", "--seed", "1", "--out", str(out),
               "--save-trajectory", "--snapshots", "1,12", "--frame-stride", "4",
               "--frame-width", "200", "--param", "r_comm=0.55", "--solver", "clarabel",
               "--quiet"])
    assert rc == 0
    assert "LOS-disconnected steps" in capsys.readouterr().out
    for name in ("metrics.csv", "summary.json", "trajectory.npz", "rollout.gif",
                 "snapshot_t0001.png", "snapshot_t0012.png"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["params"] == {"r_comm": 0.55, "solver": "clarabel"}
    assert summary["limits"]["r_comm"] == 0.55 and summary["shield_params"]["solver"] == "clarabel"
    rc = main(["rollout", "--config", str(out / "summary.json"), "--out", str(tmp_path / "b"),
               "--quiet"])
    assert rc == 0
    strip = lambda rows: [{k: v for k, v in r.items() if k not in ("filter_ms", "run_id")}  # noqa: E731
                          for r in rows]
    assert strip(read_csv(out / "metrics.csv")) == strip(read_csv(tmp_path / "b" / "metrics.csv"))


def test_compare_and_scale_commands(tmp_path, capsys):
    assert main(["compare", "--num-robots", "6", "--steps", "6", "--methods", "mlccst", "none",
                 "--no-animation", "--out", str(tmp_path / "c"), "--quiet"]) == 0
    assert "| none |" in capsys.readouterr().out
    assert (tmp_path / "c" / "compare.png").is_file()
    assert (tmp_path / "c" / "none" / "metrics.csv").is_file()
    args = ["scale", "--sizes", "6", "8", "--trials", "1", "--methods", "mccst", "--steps", "4",
            "--backend", "serial", "--out", str(tmp_path / "s"), "--quiet"]
    assert main(args) == 0
    assert "2 trials run, 0 already" in capsys.readouterr().out
    assert main(args) == 0
    assert "0 trials run, 2 already" in capsys.readouterr().out
    assert len(read_csv(tmp_path / "s" / "scale.csv")) == 2
    assert (tmp_path / "s" / "scale.png").is_file()


@pytest.mark.parametrize("args, words", [
    (["rollout", "--method", "bogus"], "invalid choice"),
    (["rollout", "--num-robots", "1", "--steps", "2"], "num_robots"),
    (["rollout", "--scenario", "does/not/exist.toml", "--steps", "2"], "does not exist"),
    (["rollout", "--param", "r_com=0.5", "--steps", "2"], "unknown parameter 'r_com'"),
    (["rollout", "--param", "r_comm=far", "--steps", "2"], "expects a float"),
    (["rollout", "--snapshots", "1,x"], "--snapshots"),
    (["compare", "--methods", "mlccst", "nope"], "invalid choice"),
    (["scale", "--sizes", "1", "--trials", "1"], "team sizes"),
    (["scale", "--scenario", "missing.toml", "--trials", "1", "--sizes", "6"], "missing.toml"),
    (["rollout", "--config", "no_such_summary.json"], "does not exist"),
    (["rollout", "--steps", "ten"], "invalid int"),
    (["rollout", "--seed", "-1", "--steps", "2"], "seed must be an integer >= 0"),
    (["compare", "--seed", "-1", "--steps", "2"], "seed must be an integer >= 0"),
    (["scale", "--sizes", "6", "--trials", "1", "--solver", "nosuch"], "not installed"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_options_fail_with_one_line(tmp_path, capsys, args, words):
    if args[0] in ("rollout", "compare", "scale"):
        args = [*args, "--out", str(tmp_path / "o"), "--quiet"]
    try:
        code = main(args)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    err = capsys.readouterr().err
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert words in lines[0] and "Traceback" not in err
    assert not (tmp_path / "o" / "metrics.csv").exists()


def test_module_entry_point_bad_option_has_no_traceback():
    r = run_module("rollout", "--num-robots", "1", "--steps", "2", "--quiet")
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert r.stderr.startswith("mlccst rollout: error:")
    r = run_module("rollout", "--method", "bogus")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = run_module("--help")
    assert r.returncode == 0 and "rollout" in r.stdout and "scale" in r.stdout


def test_every_seeds_option_has_one_syntax_and_meaning(capsys):
    """``LO:HI`` excludes HI and ``LO-HI`` includes it, in ``maps --seeds`` and ``eval
    --seeds`` alike (``maps`` read only the first, ``eval`` only the second); ``eval`` keeps
    its named sets."""
    from mlccst_env.cli import build_parser
    from mlccst_env.cli.training import parse_seeds as eval_seeds
    from mlccst_env.errors import ConfigError
    from mlccst_env.experiments import maps
    from mlccst_env.experiments.seeds import parse_seeds
    from mlccst_env.training.seeds import TEST_SEEDS

    for parse in (parse_seeds, maps.parse_seeds, eval_seeds):
        assert parse("0:3") == parse("0-2") == parse("0,1,2") == (0, 1, 2)
        assert parse("7") == (7,) and parse("0:2,10-11") == (0, 1, 10, 11)
        for bad, why in (("5:5", "names no seed"), ("1,1", "seed 1 twice"), ("-1", ">= 0"),
                         ("a:b", "--seeds expects LO:HI")):
            with pytest.raises(ConfigError, match=why):
                parse(bad)
    assert eval_seeds("test") == TEST_SEEDS
    with pytest.raises(ConfigError, match="--seeds expects"):
        maps.parse_seeds("test")  # the named sets are eval's
    parser = build_parser()
    for command in (["maps"], ["eval", "MODEL"]):
        with pytest.raises(SystemExit):
            parser.parse_args([*command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "LO:HI (HI excluded), LO-HI (HI included)" in text, command
