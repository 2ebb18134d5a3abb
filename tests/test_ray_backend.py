"""Ray backend of the scale sweep: same rows as the local pool, failures and resume, no ray."""

import os
import socket
import sys
from pathlib import Path

import pytest

from mlccst_env import cli
from mlccst_env.errors import ConfigError, MissingDependencyError
from mlccst_env.experiments import TRIAL_COLUMNS, read_csv, run_scale
from mlccst_env.experiments import scale as scale_mod

GRID = {"sizes": (8, 10), "trials": 2, "methods": ("mlccst", "mccst"), "steps": 20}
#: everything in a row but the timings is a pure function of the trial spec
DETERMINISTIC = [c for c in TRIAL_COLUMNS if c not in ("mean_filter_ms", "max_filter_ms",
                                                         "wall_time_s")]


def _by_key(rows):
    return {(r["size"], r["seed"], r["method"]): r for r in rows}


@pytest.fixture(scope="module")
def ray_runtime():
    """One local 2-CPU runtime shared by the tests that do not test its start and stop."""
    ray = pytest.importorskip("ray")
    started = not ray.is_initialized()
    if started:
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
                 logging_level="ERROR")
    yield ray
    if started:
        ray.shutdown()


def test_ray_sweep_equals_local_backend(tmp_path):
    ray = pytest.importorskip("ray")
    was_running = ray.is_initialized()  # True only if xdist ran a fixture test here first
    local = run_scale(**GRID, out_dir=tmp_path / "process", workers=2, backend="process",
                      progress=False, figure=False)
    assert local.ran == 8 and all(r["status"] == "ok" for r in local.rows)

    res = run_scale(**GRID, out_dir=tmp_path / "ray", workers=2, backend="ray", progress=False)
    assert (res.ran, res.skipped, res.not_run) == (8, 0, 0)
    assert ray.is_initialized() == was_running  # a runtime it started is stopped again
    assert (tmp_path / "ray" / "scale.png").stat().st_size > 0

    a = _by_key(read_csv(tmp_path / "process" / "scale.csv"))
    b = _by_key(read_csv(tmp_path / "ray" / "scale.csv"))
    assert len(a) == len(b) == 8 and a.keys() == b.keys()
    for key in a:
        assert [a[key][c] for c in DETERMINISTIC] == [b[key][c] for c in DETERMINISTIC], key
    assert [(s["size"], s["method"]) for s in res.stats] == \
           [(s["size"], s["method"]) for s in local.stats]


def test_failing_and_crashing_trials_are_recorded_and_sweep_finishes(ray_runtime, tmp_path,
                                                                     monkeypatch):
    real = scale_mod.run_trial
    marker = str(tmp_path / "failed_once")

    def faulty(spec):  # defined locally, so Ray ships it to the workers by value
        if spec.key == (10, 1, "mlccst"):
            raise RuntimeError("boom in the task")
        if spec.key == (8, 1, "mlccst"):
            os._exit(3)  # the worker process dies
        if spec.key == (8, 0, "mlccst") and not Path(marker).exists():
            Path(marker).touch()  # fails on its first attempt only: the retry succeeds
            raise RuntimeError("transient")
        return real(spec)

    grid = dict(GRID, methods=("mlccst",), figure=False)
    monkeypatch.setattr(scale_mod, "run_trial", faulty)
    res = run_scale(**grid, out_dir=tmp_path / "s", backend="ray", progress=False)
    assert res.ran == 4 and res.not_run == 0
    rows = _by_key(read_csv(tmp_path / "s" / "scale.csv"))
    assert len(rows) == 4
    status = {k: r["status"] for k, r in rows.items()}
    assert status == {(8, 0, "mlccst"): "ok", (10, 0, "mlccst"): "ok",
                      (8, 1, "mlccst"): "failed", (10, 1, "mlccst"): "failed"}
    assert rows[(10, 1, "mlccst")]["error"].startswith("RuntimeError on Ray after 2 attempts")
    assert "boom in the task" in rows[(10, 1, "mlccst")]["error"]
    assert "Worker" in rows[(8, 1, "mlccst")]["error"]
    assert all("\n" not in (r["error"] or "") for r in rows.values())
    assert [s["ok"] for s in res.stats] == [1, 1]

    monkeypatch.setattr(scale_mod, "run_trial", real)
    assert run_scale(**grid, out_dir=tmp_path / "s", backend="ray", progress=False).ran == 0
    res = run_scale(**grid, out_dir=tmp_path / "s", backend="ray", retry_failed=True,
                    progress=False)
    assert res.ran == 2 and all(r["status"] == "ok" for r in res.rows)


def test_cli_ray_backend(ray_runtime, tmp_path, capsys):
    out = tmp_path / "s"
    assert cli.main(["scale", "--sizes", "8", "--trials", "1", "--methods", "mccst",
                     "--steps", "5", "--backend", "ray", "--quiet", "--out", str(out)]) == 0
    assert "1 trials run" in capsys.readouterr().out
    assert [r["status"] for r in read_csv(out / "scale.csv")] == ["ok"]


def test_without_ray_the_error_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    out = tmp_path / "s"
    rc = cli.main(["scale", "--sizes", "8", "--trials", "1", "--methods", "mlccst",
                   "--steps", "3", "--backend", "ray", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1
    assert err.startswith("mlccst scale: error:") and "pip install 'mlccst_env[ray]'" in err
    assert not out.exists()  # refused before touching the output directory
    with pytest.raises(MissingDependencyError, match=r"mlccst_env\[ray\]"):
        run_scale(sizes=(8,), trials=1, backend="ray", progress=False)


def test_address_needs_the_ray_backend():
    with pytest.raises(ConfigError, match="backend='ray'"):
        run_scale(sizes=(8,), trials=1, backend="serial", address="auto", progress=False)


def test_unreachable_address_fails_fast(tmp_path):
    pytest.importorskip("ray")
    with socket.socket() as sock:  # a port that was free a moment ago: nothing listens
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(ConfigError, match="no Ray head answers"):
        run_scale(sizes=(8,), trials=1, steps=3, backend="ray", address=f"127.0.0.1:{port}",
                  out_dir=tmp_path, progress=False)
