"""Experiments API: rollout files and rerun, trajectory contract, compare, scale and resume."""

import json

import numpy as np
import pytest

from mlccst_env.agents import TaskPolicy
from mlccst_env.errors import ConfigError, MLCCSTError
from mlccst_env.experiments import (
    CSV_COLUMNS,
    METRIC_COLUMNS,
    RolloutConfig,
    TrialSpec,
    comparable,
    parse_param,
    read_csv,
    run_compare,
    run_rollout,
    run_scale,
    run_trial,
    verify_run,
)
from mlccst_env.experiments import scale as scale_mod

N, T = 8, 50


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rollout")
    cfg = RolloutConfig(num_robots=N, steps=T, seed=3, save_trajectory=True,
                        snapshots=(0, 1, T), frame_stride=10, frame_width=320)
    return run_rollout(cfg, out_dir=out, progress=False), out


def test_rollout_writes_every_file(short_run):
    res, out = short_run
    for name in ("metrics.csv", "summary.json", "trajectory.npz", "rollout.gif",
                 "snapshot_t0000.png", "snapshot_t0001.png", f"snapshot_t{T:04d}.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    rows = read_csv(out / "metrics.csv")
    assert len(rows) == T and list(rows[0]) == [*METRIC_COLUMNS, "run_id"]
    assert [r["step"] for r in rows] == list(range(1, T + 1))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["versions"]["mlccst_env"]
    # one run id ties the files together, and run.json lists them
    assert {r["run_id"] for r in rows} == {summary["run_id"]} == {res.run_id}
    assert str(np.load(out / "trajectory.npz")["run_id"]) == res.run_id
    manifest = verify_run(out)
    assert manifest["run_id"] == res.run_id and "metrics.csv" in manifest["files"]
    agg = summary["aggregates"]
    for key in ("mean_filter_ms", "min_robot_distance", "min_obstacle_distance",
                "final_task_distance", "min_lambda2", "mean_perturbation",
                "disconnected_steps", "collision_steps", "fallbacks"):
        assert key in agg
    assert agg["steps"] == T and agg["collision_steps"] == 0 and agg["disconnected_steps"] == 0
    assert summary["files"]["gif"] == "rollout.gif"


def test_filter_warmup_is_reported_apart_from_the_mean(short_run):
    """The first filter call (compile / warm-up, ~160 ms) is filter_warmup_ms; the mean, p95
    and max are of the steps after it, so the mean can no longer sit above the p95."""
    from mlccst_env.experiments import summarize

    res, _ = short_run
    ms = np.array([r["filter_ms"] for r in res.records])
    agg = res.summary["aggregates"]
    assert agg["filter_warmup_ms"] == ms[0]
    assert agg["mean_filter_ms"] == pytest.approx(ms[1:].mean())
    assert agg["p95_filter_ms"] == pytest.approx(np.percentile(ms[1:], 95))
    assert agg["max_filter_ms"] == ms[1:].max()
    rows = [dict(res.records[0], filter_ms=160.0)] + [dict(r, filter_ms=0.1 * (k + 1))
                                                      for k, r in enumerate(res.records[1:])]
    s = summarize(rows)  # a slow first call moves none of the three
    assert s["filter_warmup_ms"] == 160.0 and s["max_filter_ms"] == pytest.approx(0.1 * (T - 1))
    assert s["mean_filter_ms"] <= s["p95_filter_ms"]
    assert summarize(rows[:1])["mean_filter_ms"] == 160.0  # one step: its own


def test_summary_config_reruns_to_the_same_numbers(short_run, tmp_path):
    res, out = short_run
    summary = json.loads((out / "summary.json").read_text())
    again = run_rollout(RolloutConfig.from_dict(summary["config"]), out_dir=tmp_path,
                        progress=False)
    assert comparable(again.summary) == comparable(summary)
    a, b = read_csv(out / "metrics.csv"), read_csv(tmp_path / "metrics.csv")
    drop = ("filter_ms", "run_id")
    assert [{k: v for k, v in r.items() if k not in drop} for r in a] == \
           [{k: v for k, v in r.items() if k not in drop} for r in b]


def test_trajectory_npz_contract(short_run):
    res, out = short_run
    z = np.load(out / "trajectory.npz")
    assert set(z.files) == {"positions", "headings", "bodies", "nominal", "applied", "groups",
                            "tree_edges", "obstacle_vertices", "obstacle_offsets", "r_comm",
                            "r_safe", "r_obs", "dt", "run_id"}
    assert z["run_id"].shape == () and z["run_id"].dtype.kind == "U"
    assert z["positions"].shape == (T + 1, N, 2) and z["positions"].dtype == np.float64
    assert z["headings"].shape == (T + 1, N) and z["bodies"].shape == (T + 1, N, 2)
    np.testing.assert_array_equal(z["bodies"], z["positions"])  # single integrator
    assert z["nominal"].shape == z["applied"].shape == (T, N, 2)
    assert z["groups"].shape == (N,) and np.issubdtype(z["groups"].dtype, np.integer)
    e = z["tree_edges"]
    assert e.shape == (T, N - 1, 2) and np.issubdtype(e.dtype, np.integer)
    assert e.min() >= -1 and e.max() < N
    assert np.all((e[..., 0] == -1) == (e[..., 1] == -1))  # padding rows are -1 in both
    v, off = z["obstacle_vertices"], z["obstacle_offsets"]
    assert v.ndim == 2 and v.shape[1] == 2 and off[0] == 0 and off[-1] == len(v)
    for k in ("r_comm", "r_safe", "r_obs", "dt"):
        assert z[k].shape == () and z[k].dtype == np.float64
    # the trajectory is the one the records describe
    assert np.allclose(z["positions"][0], res.trajectory["positions"][0])
    pert = np.sum((z["applied"] - z["nominal"]) ** 2, axis=(1, 2)) / N
    assert np.allclose(pert, [r["perturbation"] for r in res.records])


def test_sb3_style_policy_gets_stacked_observations():
    cfg = RolloutConfig(num_robots=N, steps=5, animation=False)
    seen = []

    class Model:  # predict only, like a trained SB3 model
        def __init__(self, scenario):
            self.inner = TaskPolicy(scenario)

        def predict(self, obs, deterministic=True):
            seen.append(obs.shape)
            return self.inner.predict(obs, deterministic=deterministic)

    from mlccst_env.scenarios import load_scenario

    res = run_rollout(cfg, policy=Model(load_scenario("paper", N)), progress=False)
    assert len(res.records) == 5 and seen == [(N, 52)] * 5
    assert res.paths == {}
    # predict gives env actions ([-1, 1]); the env scales them by u_max: full speed at the start
    speed = np.linalg.norm(res.trajectory["nominal"][0], axis=1)
    assert speed.max() == pytest.approx(0.2)


@pytest.mark.parametrize("kwargs, match", [
    ({"method": "bogus"}, "unknown method"),
    ({"num_robots": 1}, "num_robots"),
    ({"steps": 0}, "steps"),
    ({"params": {"r_com": 0.5}}, "unknown parameter"),
    ({"steps": 10, "snapshots": (11,)}, "snapshot"),
])
def test_config_refuses_bad_values(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        RolloutConfig(**kwargs)


def test_config_dict_round_trip_and_unknown_key():
    cfg = RolloutConfig(num_robots=12, params={"r_comm": 0.6}, snapshots=(1, 2))
    assert RolloutConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ConfigError, match="unknown rollout config key"):
        RolloutConfig.from_dict({"stepz": 3})


def test_parse_param_types():
    assert parse_param("r_comm=0.6") == ("r_comm", 0.6)
    assert parse_param("polygon_sides=8") == ("polygon_sides", 8)
    assert parse_param("prune=false") == ("prune", False)
    assert parse_param("solver=osqp") == ("solver", "osqp")
    for bad in ("r_comm", "bogus=1", "r_comm=abc", "prune=maybe"):
        with pytest.raises(ConfigError):
            parse_param(bad)


def test_compare_tiny(tmp_path):
    cfg = RolloutConfig(num_robots=N, steps=15, snapshots=(1, 15), frame_stride=5,
                        frame_width=240)
    res = run_compare(cfg, ["mlccst", "mccst"], out_dir=tmp_path, progress=False)
    for m in ("mlccst", "mccst"):
        assert len(read_csv(tmp_path / m / "metrics.csv")) == 15
    for name in ("compare.png", "compare.md", "compare.json", "snapshots.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert [r["method"] for r in res.table] == ["mlccst", "mccst"]
    assert "| mlccst |" in (tmp_path / "compare.md").read_text()
    with pytest.raises(ConfigError, match="unknown method"):
        run_compare(cfg, ["mlccst", "nope"])


GRID = {"sizes": (6, 8), "trials": 2, "methods": ("mlccst", "mccst"), "steps": 5}


def test_scale_tiny_and_resume(tmp_path, monkeypatch):
    res = run_scale(**GRID, out_dir=tmp_path, backend="serial", progress=False)
    assert res.ran == 8 and res.skipped == 0
    rows = read_csv(tmp_path / "scale.csv")
    assert len(rows) == 8 and list(rows[0]) == list(CSV_COLUMNS)
    assert {r["run_id"] for r in rows} == {res.run_id}
    assert all(r["status"] == "ok" for r in rows)
    assert (tmp_path / "scale.png").stat().st_size > 0
    assert "± " in (tmp_path / "scale.md").read_text()
    assert {(s["size"], s["method"]) for s in res.stats} == {
        (6, "mlccst"), (6, "mccst"), (8, "mlccst"), (8, "mccst")}

    # simulate a kill: keep 5 rows and a half-written sixth line
    text = (tmp_path / "scale.csv").read_text().splitlines()
    (tmp_path / "scale.csv").write_text("\n".join(text[:6]) + "\n" + text[6][:10])
    lost = {(r["size"], r["seed"], r["method"]) for r in rows[5:]}
    ran = []
    real = scale_mod.run_trial

    def counting(spec):
        ran.append(spec.key)
        return real(spec)

    monkeypatch.setattr(scale_mod, "run_trial", counting)
    res2 = run_scale(**GRID, out_dir=tmp_path, backend="serial", progress=False, figure=False)
    assert set(ran) == lost and len(ran) == 3
    assert res2.ran == 3 and res2.skipped == 5
    rows2 = read_csv(tmp_path / "scale.csv")
    assert len(rows2) == 8
    assert {(r["size"], r["seed"], r["method"]) for r in rows2} == \
           {(r["size"], r["seed"], r["method"]) for r in rows}
    ran.clear()
    run_scale(**GRID, out_dir=tmp_path, backend="serial", progress=False, figure=False)
    assert ran == []  # nothing left to do
    with pytest.raises(ConfigError, match="other settings"):
        run_scale(**dict(GRID, steps=9), out_dir=tmp_path, backend="serial", progress=False)


def test_failed_trial_is_recorded_not_fatal(tmp_path):
    row = run_trial(TrialSpec(6, 0, "mlccst", steps=3, params={"solver": "no_such_solver"}))
    assert row["status"] == "failed" and "no_such_solver" in row["error"]
    assert "\n" not in row["error"]


def test_failed_trials_are_retried_on_request(tmp_path, monkeypatch):
    real = scale_mod.run_trial
    monkeypatch.setattr(scale_mod, "run_trial",
                        lambda s: dict(real(s), status="failed", error="boom")
                        if s.method == "mccst" else real(s))
    grid = dict(GRID, sizes=(6,), trials=1, figure=False)
    res = run_scale(**grid, out_dir=tmp_path, backend="serial", progress=False)
    assert sorted(r["status"] for r in res.rows) == ["failed", "ok"]
    assert [s["ok"] for s in res.stats if s["method"] == "mccst"] == [0]
    monkeypatch.setattr(scale_mod, "run_trial", real)
    assert run_scale(**grid, out_dir=tmp_path, backend="serial", progress=False).ran == 0
    res = run_scale(**grid, out_dir=tmp_path, backend="serial", retry_failed=True,
                    progress=False)
    assert res.ran == 1 and all(r["status"] == "ok" for r in res.rows)


def test_scale_process_backend(tmp_path):
    res = run_scale(sizes=(6,), trials=2, methods=("mlccst",), steps=5, out_dir=tmp_path,
                    workers=2, backend="process", progress=False, figure=False)
    assert res.ran == 2 and all(r["status"] == "ok" for r in res.rows)
    serial = run_scale(sizes=(6,), trials=2, methods=("mlccst",), steps=5, backend="serial",
                       progress=False)
    key = lambda r: (r["seed"], r["method"])  # noqa: E731
    for a, b in zip(sorted(res.rows, key=key), sorted(serial.rows, key=key), strict=True):
        assert a["final_task_distance"] == pytest.approx(b["final_task_distance"], abs=1e-15)


def test_scale_refuses_bad_grid():
    with pytest.raises(ConfigError):
        run_scale(sizes=(1,), trials=1, backend="serial", progress=False)
    with pytest.raises(ConfigError):
        run_scale(sizes=(6,), trials=1, methods=("bogus",), backend="serial", progress=False)
    with pytest.raises(ConfigError):
        run_scale(sizes=(6,), trials=1, backend="threads", progress=False)
    with pytest.raises(MLCCSTError):
        run_scale(sizes=(6,), trials=1, scenario="missing.toml", backend="serial",
                  progress=False)
