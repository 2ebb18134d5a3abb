"""Team success, the package's one definition (``mlccst_env.world.success``): every
robot within 1 cm of its task region, at the horizon and the first step it holds; in the
rollout summary, and in ``mlccst eval`` paired across seeds (bootstrap CI and McNemar's exact
test)."""

from __future__ import annotations

import numpy as np
import pytest

from mlccst_env import metrics
from mlccst_env.scenarios import load_scenario
from mlccst_env.training.evaluate import (
    SUCCESS_TOL,
    _stats,
    format_table,
    mcnemar_p,
    success_figures,
    success_regions,
    success_steps,
)
from mlccst_env.world.tasks import CLUSTER_SPACING


def _on_region(scenario, rng) -> np.ndarray:
    """Positions (N, 2) on each robot's task region: on its circle, or a rendezvous pair
    r_safe apart astride its site (the closest the shield lets them get)."""
    g = scenario.groups
    angle = rng.uniform(0, 2 * np.pi, len(g))
    r = scenario.radii[g]
    x = scenario.sites[g] + r[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
    for k in np.flatnonzero(scenario.radii == 0).tolist():
        idx = np.flatnonzero(g == k)
        half = 0.5 * scenario.limits.r_safe * np.array([1.0, 0.0])
        x[idx] = scenario.sites[k] + np.array([half, -half])[: len(idx)]
    return x


def test_success_is_every_robot_within_a_centimetre_of_its_region():
    sc = load_scenario("paper", 8)
    assert (sc.radii == 0).sum() == 1  # one rendezvous subgroup (of two robots)
    rng = np.random.default_rng(0)
    on = _on_region(sc, rng)
    circle = int(np.flatnonzero(sc.radii[sc.groups] > 0)[0])
    far = on.copy()
    far[circle] += 0.02 * (on[circle] - sc.sites[sc.groups[circle]]) / sc.radii[sc.groups[circle]]
    near = on.copy()
    near[circle] += 0.009 * (on[circle] - sc.sites[sc.groups[circle]]) / sc.radii[
        sc.groups[circle]]
    start = on + 1.0  # the step-0 state is not a step
    got = success_steps(np.stack([start, on, far, near]), sc)
    assert got.tolist() == [True, False, True]
    # the circle robots: the package's own task distance
    for x, ok in zip((on, far, near), got, strict=True):
        circ = sc.radii[sc.groups] > 0
        assert (metrics.task_distances(x, sc)[circ].max() <= SUCCESS_TOL) == ok


def test_a_rendezvous_region_is_the_disc_its_robots_pack_into():
    sc = load_scenario("paper", 8)
    sites, radii, discs = success_regions(sc)
    k = int(np.flatnonzero(sc.radii == 0)[0])
    assert discs.tolist() == (sc.radii == 0).tolist()
    # two robots: the site and one lattice neighbour 1.25 r_safe away
    assert radii[k] == pytest.approx(CLUSTER_SPACING * sc.limits.r_safe)
    assert radii[~discs] == pytest.approx(sc.radii[~discs])
    on = _on_region(sc, np.random.default_rng(1))
    idx = np.flatnonzero(sc.groups == k)
    out = on.copy()
    out[idx[0]] = sites[k] + np.array([radii[k] + 0.015, 0.0])  # 1.5 cm outside the disc
    inside = on.copy()
    inside[idx[0]] = sites[k] + np.array([radii[k] + 0.005, 0.0])
    assert success_steps(np.stack([on, on, out, inside]), sc).tolist() == [True, False, True]


def test_success_figures_at_each_horizon():
    s = np.array([False, False, True, True, False])
    assert success_figures(s, 5) == (0.0, 3.0)  # there at step 3, lost it by the end
    assert success_figures(s, 4) == (1.0, 3.0)
    assert success_figures(s, 2) == (0.0, 3.0)  # never within 2 steps: h + 1
    assert success_figures(np.ones(3, dtype=bool), 3) == (1.0, 1.0)


def test_mcnemar_counts_only_the_discordant_seeds():
    assert mcnemar_p([1, 0, 1], [1, 0, 1]) == 1.0
    # 6 seeds where only the learned policy succeeded, none the other way: 2 / 2^6
    assert mcnemar_p([1] * 6 + [1, 0], [0] * 6 + [1, 0]) == pytest.approx(2 / 64)
    assert mcnemar_p([0, 0, 1], [1, 1, 0]) == pytest.approx(1.0)


def test_paired_stats_report_success_counts_and_the_test():
    rows = []
    for seed in range(10):
        for policy, ok in (("trained", seed < 8), ("scripted", seed < 2)):
            rows.append({"policy": policy, "seed": seed, "horizon": 50,
                         **{k: 0.0 for k in ("final_task_distance", "mean_task_distance",
                                              "intervened_fraction", "disconnected_steps",
                                              "collision_steps", "fallbacks",
                                              "mean_perturbation", "min_lambda2")},
                         "team_success": float(ok), "first_success_step": 10.0 if ok else None})
    st = _stats(rows, [50], 0.95)[50]
    s = st["team_success"]
    assert (s["trained_count"], s["scripted_count"], s["better"]) == (8, 2, 6)
    assert s["diff"] == pytest.approx(0.6) and s["ci"][0] > 0
    assert s["p_value"] == pytest.approx(2 / 64)
    f = st["first_success_step"]  # never (None) counts as step 51, and the stats say so
    assert f["better"] == 6 and f["diff"] == pytest.approx(-41 * 0.6)
    assert (f["never_counts_as"], f["trained_never"], f["scripted_never"]) == (51, 2, 8)
    assert "(2 vs 8 teams never, counted as step 51)" in format_table(
        {"stats": {50: st}, "confidence": 0.95})


def test_one_definition_of_team_success_everywhere():
    """eval, the rollout summary and the benchmark share world.success' definition;
    the old names stay importable from training.evaluate."""
    import importlib
    import sys
    from pathlib import Path

    from mlccst_env.training import evaluate
    from mlccst_env.world import success

    assert evaluate.SUCCESS_TOL is success.SUCCESS_TOL == 0.01
    for name in ("success_regions", "success_steps", "success_figures"):
        assert getattr(evaluate, name) is getattr(success, name)
    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    try:
        bench = importlib.import_module("generated_maps")
    finally:
        sys.path.pop(0)
    assert "team_success" in bench.COLUMNS and "success" not in bench.COLUMNS
    assert bench.NEAR_DISTANCE == 0.05  # the old figure, under its own name


ON_TASK = """
name = "on_task"
workspace = [[-1.0, -1.0], [1.0, 1.0]]
[[subgroups]]
behavior = "circle"
site = [0.0, 0.0]
radius = 0.15
positions = [[0.2, 0.0], [-0.2, 0.0]]
[[subgroups]]
behavior = "rendezvous"
site = [0.45, 0.0]
positions = [[0.45, 0.0], [0.5, 0.0]]
"""


def test_the_rollout_summary_reports_team_success_of_its_trajectory(tmp_path):
    """summary.json's team_success and first_success_step are success_figures of the
    trajectory it ran; a team that never got there has first_success_step null."""
    from mlccst_env.experiments import RolloutConfig, run_rollout

    path = tmp_path / "on_task.toml"
    path.write_text(ON_TASK)  # circle robots 5 cm outside their circle: there in a while
    res = run_rollout(RolloutConfig(scenario=str(path), steps=30, animation=False),
                      progress=False)
    agg = res.summary["aggregates"]
    success = success_steps(res.trajectory["positions"], load_scenario(path))
    team, first = success_figures(success, 30)
    assert agg["team_success"] is True and team == 1.0
    assert agg["first_success_step"] == first and 1 < first < 30
    out = tmp_path / "never"
    res = run_rollout(RolloutConfig(num_robots=8, steps=20, animation=False), out_dir=out,
                      progress=False)
    success = success_steps(res.trajectory["positions"], load_scenario("paper", 8))
    assert success_figures(success, 20) == (0.0, 21.0)  # never: h + 1 in paired stats
    import json

    written = json.loads((out / "summary.json").read_text())["aggregates"]
    assert written["team_success"] is False and written["first_success_step"] is None


def test_compare_runs_pairs_two_learned_policies_by_seed():
    from mlccst_env.errors import InputError
    from mlccst_env.training.evaluate import compare_runs

    def result(values, seeds=(1, 2, 3)):
        rows = [{"policy": "trained", "seed": s, "horizon": 10, "final_task_distance": v}
                for s, v in zip(seeds, values, strict=True)]
        rows += [{"policy": "scripted", "seed": s, "horizon": 10, "final_task_distance": 9.0}
                 for s in seeds]
        return {"seeds": list(seeds), "horizons": [10], "per_seed": rows[::-1]}

    c = compare_runs(result([0.1, 0.5, 0.2]), result([0.3, 0.4, 0.6]))[10]
    assert c["diff"] == pytest.approx((-0.2 + 0.1 - 0.4) / 3) and c["better"] == 2
    assert c["n"] == 3 and c["ci"][0] <= c["diff"] <= c["ci"][1]
    with pytest.raises(InputError, match="same seeds"):
        compare_runs(result([0.1] * 3), result([0.1] * 3, seeds=(4, 5, 6)))


@pytest.mark.parametrize("scenario", ["random", "random:3"])
def test_eval_on_maps_the_policy_never_saw(scenario):
    """``mlccst eval --scenario``: the shipped model (trained on ``paper``) on generated maps,
    paired with the scripted policy; with ``random`` each seed S plays map random:S, whose
    task regions decide team success."""
    from pathlib import Path

    from mlccst_env.training.evaluate import evaluate

    model = Path(__file__).parents[1] / "models" / "ppo_mlccst_n8"
    res = evaluate(model, seeds=[2000, 2001], horizons=[4], animation=False, progress=False,
                   scenario=scenario)
    assert res["rollout_config"]["scenario"] == scenario
    rows = res["per_seed"]
    assert {(r["policy"], r["seed"]) for r in rows} == {
        (p, s) for p in ("trained", "scripted") for s in (2000, 2001)}
    assert all(r["horizon"] == 4 for r in rows)
