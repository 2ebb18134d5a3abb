"""Evaluate a trained policy against the scripted policy, paired by seed: :func:`evaluate`.

Both policies are rolled out through :func:`mlccst_env.experiments.run_rollout` (the code
behind ``mlccst rollout``: same per-step metrics, ``summary.json``, GIF) on the same start
seeds, scenario, team size, dynamics, shield and env options as the training run, so the only
difference is the nominal controller. Each seed is rolled out once per policy for the longest
horizon; the figures at a shorter horizon h are those of its first h steps (the policies are
deterministic and nothing in the env depends on the episode length but the truncation, so
that is exactly the h-step rollout).

For every metric (:data:`COMPARE_KEYS`) and horizon the result holds both means over seeds,
the mean of the paired difference learned - scripted with its bootstrap confidence interval
(``scipy.stats.bootstrap`` over seeds, percentile method, 10,000 resamples, fixed seed) and
on how many seeds the learned policy was better. Default seeds are
:data:`~mlccst_env.training.seeds.TEST_SEEDS`, default horizons the training ``max_cycles``
and the paper's 1,500 steps.

**Team success** is the package's one definition (:mod:`mlccst_env.world.success`,
:data:`SUCCESS_TOL`; the rollout's ``summary.json`` reports it the same way): a team has
succeeded at step t when every robot is within 1 cm of its task region after step t
(:func:`success_regions`: a circle subgroup's circle, a rendezvous subgroup's packed disc
around its site). At each horizon h a per-seed row has ``team_success`` 1.0 when that holds
at step h (the end of the h-step episode) and ``first_success_step``, the first step t <= h at
which it holds, or ``None`` (JSON ``null``) when it never does. Both are paired by seed like
every other metric; there a ``None`` first step counts as h + 1 (so lower is better and a
team that never gets there ranks last), and the statistics say so: ``never_counts_as`` (h +
1), ``trained_never`` and ``scripted_never`` (teams that never got there). For
``team_success`` the result also has McNemar's exact test (``p_value``: a two-sided binomial
test of the seeds where only one of the two policies succeeded) and the counts of succeeded
teams.
"""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..world.success import (  # noqa: F401 - team success, importable here as before
    SUCCESS_TOL,
    success_figures,
    success_regions,
    success_steps,
    success_summary,
)
from .config import TrainConfig
from .policy import TrainedPolicy, load_summary, model_file
from .seeds import TEST_SEEDS

__all__ = ["ACTION_OPTIONS", "COMPARE_KEYS", "LONG_HORIZON", "SUCCESS_TOL", "compare_runs",
           "evaluate", "format_table", "mcnemar_p", "paired_ci", "paired_stats", "policy_rows",
           "scripted_return", "success_figures",
           "success_regions", "success_steps"]

#: aggregates of ``run_rollout`` compared, and team success (lower is better except the
#: lambda_2 ones and ``team_success``)
COMPARE_KEYS = ("final_task_distance", "mean_task_distance", "team_success",
                "first_success_step", "intervened_fraction", "disconnected_steps",
                "collision_steps", "fallbacks", "mean_perturbation", "min_lambda2")
_HIGHER_IS_BETTER = ("min_lambda2", "team_success")
#: the paper's episode length, evaluated beside the training horizon
LONG_HORIZON = 1500
#: the scripted policy's records by rollout (evaluations that write nothing reuse them: the
#: scripted policy is deterministic, so evaluating many models reruns nothing)
_SCRIPTED: dict = {}


def paired_ci(diff, confidence: float = 0.95, resamples: int = 10_000,
              seed: int = 0) -> tuple[float, float]:
    """Bootstrap confidence interval (low, high) of the mean of paired differences ``diff``
    (one per seed; ``scipy.stats.bootstrap``, percentile method). All equal: (d, d)."""
    from scipy.stats import bootstrap

    d = np.asarray(diff, dtype=float)
    if len(d) < 2 or np.ptp(d) == 0.0:
        return float(d.mean()), float(d.mean())
    res = bootstrap((d,), np.mean, confidence_level=confidence, n_resamples=resamples,
                    method="percentile", random_state=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def mcnemar_p(trained, scripted) -> float:
    """McNemar's exact test of paired successes (0/1 per seed): the two-sided binomial test
    of the seeds where exactly one policy succeeded (1.0 when there are none)."""
    from scipy.stats import binomtest

    a, b = np.asarray(trained, dtype=bool), np.asarray(scripted, dtype=bool)
    only_a, only_b = int(np.sum(a & ~b)), int(np.sum(b & ~a))
    if only_a + only_b == 0:
        return 1.0
    return float(binomtest(only_a, only_a + only_b, 0.5).pvalue)


def _figures(records: list[dict], success: np.ndarray) -> dict:
    from ..experiments.rollout import summarize

    agg = summarize(records)
    agg["intervened_fraction"] = agg["intervened_steps"] / max(agg["steps"], 1)
    agg.update(success_summary(success, len(records)))  # first_success_step None: never
    return {k: None if agg[k] is None else float(agg[k]) for k in COMPARE_KEYS}


def _value(row: dict, key: str) -> float:
    """A per-seed figure for the paired statistics: ``first_success_step`` None (never)
    counts as h + 1 (module docstring)."""
    v = row[key]
    return float(row["horizon"]) + 1.0 if v is None and key == "first_success_step" else v


def evaluate(model: str | Path, seeds=TEST_SEEDS, horizons=None, shield: str | None = None,
             out_dir: str | Path | None = None, animation: bool = True, progress: bool = True,
             overwrite: bool = False, num_robots: int | None = None,
             confidence: float = 0.95, scenario: str | None = None,
             baselines=("scripted",)) -> dict:
    """Roll out the trained model and the scripted baselines on ``seeds``; compare them
    paired.

    :param model: a model file (``final_model.zip``, a checkpoint) or the run directory.
    :param seeds: start-state seeds (default :data:`~mlccst_env.training.seeds.TEST_SEEDS`,
        which no setting was chosen on; :data:`~.seeds.SELECTION_SEEDS` to choose).
    :param horizons: episode lengths to report (default: the training ``max_cycles`` and
        1,500 steps).
    :param shield: shield method (default: the training one).
    :param num_robots: team size (default: the training one). The policy is shared by all
        robots and its observation does not depend on N, so a model trained at N = 8 drives a
        team of 16 as is.
    :param out_dir: the evaluation's run directory (``trained_seed<S>/`` and
        ``scripted_seed<S>/`` rollouts of the longest horizon, ``eval_summary.json``,
        ``comparison.md``, ``comparison.csv``, ``comparison.png``), built beside it and
        swapped in complete; ``None`` writes nothing.
    :param animation: write ``rollout.gif`` for the first seed of each policy.
    :param overwrite: replace an earlier evaluation in ``out_dir`` (else refused).
    :param confidence: level of the paired intervals.
    :param scenario: evaluate on another scenario than the training one (default): a built-in
        name, a TOML file, ``"random:S"`` (one generated map) or ``"random"`` (seed S plays the
        generated map ``random:S``: maps the policy never saw).
    :param baselines: the scripted controllers to compare with (names of
        :data:`~mlccst_env.experiments.config.SCRIPTED_POLICIES`: ``"scripted"``, the plain
        task policy, and ``"escape"``, :class:`~mlccst_env.agents.EscapePolicy`), each rolled
        out on the same seeds under the trained policy's env options; their per-seed rows
        carry their own ``policy`` name and ``<name>_seed<S>/`` rollouts.
    :returns: ``{"model", "rollout_config", "method", "seeds", "horizons", "baselines",
        "per_seed", "stats", "comparisons"}``; ``comparisons[b][h][key]`` compares the
        learned policy with baseline b: ``trained`` and ``baseline`` (the means; the
        baseline's also under its own name), ``diff`` (mean of learned - baseline), ``ci``
        (its interval), ``better`` (seeds where the learned policy was better) and ``n``;
        ``stats`` is the first baseline's (so ``stats[h][key]["scripted"]`` is the plain
        policy's mean with the default baselines).
    """
    from ..experiments.config import SCRIPTED_POLICIES
    from ..validation import choice

    names = (baselines,) if isinstance(baselines, str) else tuple(
        V.sequence("evaluate", "baselines", baselines))
    if not names:
        raise ConfigError(f"evaluate needs at least one baseline of {SCRIPTED_POLICIES}")
    for name in names:
        choice("evaluate", "baselines", name, SCRIPTED_POLICIES)
    if len(set(names)) != len(names):
        raise ConfigError(f"evaluate baselines must differ, got {list(names)}")
    from ..experiments import RolloutConfig

    seeds = [V.integer("evaluate", f"seeds[{i}]", s, low=0)
             for i, s in enumerate(V.sequence("evaluate", "seeds", seeds))]
    if not seeds:
        raise ConfigError("evaluate needs at least one seed")
    if horizons is not None:
        horizons = [V.integer("evaluate", f"horizons[{i}]", h, low=1)
                    for i, h in enumerate(V.sequence("evaluate", "horizons", horizons))]
    if num_robots is not None:
        V.integer("evaluate", "num_robots", num_robots, low=1)
    V.number("evaluate", "confidence", confidence, low=0.0, high=1.0, low_open=True,
             high_open=True)
    path = Path(model)
    model_path = model_file(path)
    config = TrainConfig.from_dict(load_summary(path)["config"])
    method = shield or config.shield
    hs = sorted(set(horizons or (config.max_cycles, LONG_HORIZON)))
    base = RolloutConfig(scenario=scenario or config.scenario,
                         num_robots=config.num_robots if num_robots is None else num_robots,
                         method=method, dynamics=config.dynamics, steps=hs[-1],
                         params=dict(config.params))
    options = config.env_options()
    policies: dict = {"trained": TrainedPolicy(model_path, env_options=options,
                                               residual=config.residual)}
    policies.update(dict.fromkeys(names))

    def run(out: Path | None) -> list[dict]:
        return policy_rows(base, seeds, policies, hs, out, animation, progress, options)

    result = {"model": str(model_path), "rollout_config": base.to_dict(), "method": method,
              "seeds": seeds, "horizons": hs, "confidence": confidence,
              "baselines": list(names)}

    def compare(rows: list[dict]) -> None:
        result["per_seed"] = rows
        result["comparisons"] = {b: _stats(rows, hs, confidence, b) for b in names}
        result["stats"] = result["comparisons"][names[0]]

    if out_dir is None:
        compare(run(None))
        return result
    from ..experiments.outputs import Staging

    with Staging(out_dir, "eval", overwrite) as st:
        compare(run(st.path))
        _write(result, st.path)
        st.commit()
    result["out"] = str(st.out)
    return result


#: env options that change how an action is applied: a trained policy's, never a scripted
#: baseline's (:func:`policy_rows`)
ACTION_OPTIONS = ("action_mode", "subgoal_range", "hold_in_region", "hold_fade", "hold_escape",
                  "escape_trigger", "nominal")


def policy_rows(base, seeds, policies: dict, horizons, out: Path | None = None,
                animation: bool = False, progress: bool = False,
                env_options: dict | None = None) -> list[dict]:
    """Per-seed figures of several policies on the same start states: for every seed and
    policy one rollout of ``base`` (a :class:`~mlccst_env.experiments.RolloutConfig` of the
    longest horizon) and one row per horizon (``policy``, ``seed``, ``horizon`` and the
    :data:`COMPARE_KEYS`). ``policies`` maps a name to a policy object, or to ``None`` for
    the scripted controller of that name (``"scripted"``, ``"escape"``; those rollouts are
    cached in-process when nothing is written). ``out``: each rollout's files in
    ``out/<name>_seed<S>/`` (the first seed's with a GIF when ``animation``). With
    ``base.scenario == "random"`` seed S plays the generated map ``random:S``."""
    from ..experiments import run_rollout
    from ..scenarios import load_scenario
    from ..shield.params import split_params

    options = dict(env_options or {})
    # a scripted baseline commands velocities itself: the options that change how an action
    # is applied (sub-goal offsets, the hold near the regions, the env's own controller) are
    # the trained policy's, not the baseline's (they would replace its commands)
    baseline_options = {k: v for k, v in options.items() if k not in ACTION_OPTIONS}
    hs = sorted(int(h) for h in horizons)
    limits = split_params(base.params)[0]
    per_seed_map = base.scenario == "random"  # seed S plays the generated map random:S
    fixed_map = None if per_seed_map else load_scenario(base.scenario, base.num_robots, **limits)

    def map_of(seed: int):
        """The scenario seed ``seed`` plays (its task regions decide team success)."""
        if fixed_map is not None:
            return fixed_map
        return load_scenario(f"random:{seed}", base.num_robots, **limits)

    rows = []
    for k, seed in enumerate(int(s) for s in seeds):
        cfg = base.replace(seed=seed, animation=bool(animation and k == 0))
        for name, policy in policies.items():
            sub = out / f"{name}_seed{seed}" if out is not None else None
            run_cfg = cfg if policy is not None else cfg.replace(policy=name)
            opts = options if policy is not None else baseline_options
            key = (policy is None and out is None
                   and json.dumps([run_cfg.to_dict(), opts], sort_keys=True))
            cached = _SCRIPTED.get(key) if key else None
            if cached is None:
                res = run_rollout(run_cfg, policy=policy, out_dir=sub, progress=progress,
                                  env_options=opts)
                cached = (res.records, success_steps(res.trajectory["positions"],
                                                     map_of(seed)))
                if key:
                    _SCRIPTED[key] = cached
            records, success = cached
            for h in hs:
                rows.append({"policy": name, "seed": seed, "horizon": h,
                             **_figures(records[:h], success)})
    return rows


def paired_stats(rows: list[dict], horizons, confidence: float = 0.95,
                 baseline: str = "scripted", learned: str = "trained") -> dict:
    """Paired statistics of policy ``learned`` against ``baseline`` over the rows of
    :func:`policy_rows` (:func:`evaluate`'s ``comparisons``): per horizon and
    :data:`COMPARE_KEYS` entry both means (the baseline's under ``baseline`` and under its
    name), the mean difference ``learned - baseline`` with its bootstrap interval, the seeds
    where ``learned`` was better, and for team success McNemar's test and the counts."""
    return _stats(rows, sorted(int(h) for h in horizons), confidence, baseline, learned)


def _stats(rows: list[dict], horizons: list[int], confidence: float,
           baseline: str = "scripted", learned: str = "trained") -> dict:
    """:func:`paired_stats` (the baseline's figures are under ``baseline`` and under its
    name)."""
    out: dict = {}
    for h in horizons:
        at = {p: sorted((r for r in rows if r["policy"] == p and r["horizon"] == h),
                        key=lambda r: r["seed"]) for p in (learned, baseline)}
        out[h] = {}
        for key in COMPARE_KEYS:
            a = np.array([_value(r, key) for r in at[learned]])
            b = np.array([_value(r, key) for r in at[baseline]])
            d = a - b
            lo, hi = paired_ci(d, confidence)
            better = d > 0 if key in _HIGHER_IS_BETTER else d < 0
            s = out[h][key] = {"trained": float(a.mean()), "baseline": float(b.mean()),
                               baseline: float(b.mean()), "diff": float(d.mean()),
                               "ci": [lo, hi], "better": int(better.sum()), "n": len(d)}
            if key == "team_success":
                s.update(p_value=mcnemar_p(a, b), trained_count=int(a.sum()),
                         baseline_count=int(b.sum()), **{f"{baseline}_count": int(b.sum())})
            if key == "first_success_step":  # the teams that never got there, named
                s.update(never_counts_as=h + 1, trained_never=int(np.sum(a > h)),
                         baseline_never=int(np.sum(b > h)),
                         **{f"{baseline}_never": int(np.sum(b > h))})
    return out


def compare_runs(a: dict | str | Path, b: dict | str | Path, metric: str = "final_task_distance",
                 confidence: float = 0.95) -> dict:
    """Two learned policies paired by seed: ``a`` - ``b`` of ``metric`` at every horizon both
    evaluations have, from their ``eval_summary.json`` (or :func:`evaluate`'s result); the
    seeds must be the same (the scripted policy is then the same too). Returns ``{h: {"a",
    "b", "diff", "ci", "better", "n"}}`` (``better``: seeds where ``a`` was better)."""
    from ..errors import InputError
    from ..experiments.records import read_json

    res = [read_json(Path(x) / "eval_summary.json" if Path(x).is_dir() else Path(x),
                     "evaluation summary") if not isinstance(x, dict) else x for x in (a, b)]
    if sorted(res[0]["seeds"]) != sorted(res[1]["seeds"]):
        raise InputError("compare_runs needs two evaluations on the same seeds")
    out: dict = {}
    for h in sorted(set(res[0]["horizons"]) & set(res[1]["horizons"])):
        vals = [np.array([_value(r, metric) for r in sorted(
            (r for r in x["per_seed"] if r["policy"] == "trained" and r["horizon"] == h),
            key=lambda r: r["seed"])]) for x in res]
        d = vals[0] - vals[1]
        lo, hi = paired_ci(d, confidence)
        better = d > 0 if metric in _HIGHER_IS_BETTER else d < 0
        out[h] = {"a": float(vals[0].mean()), "b": float(vals[1].mean()),
                  "diff": float(d.mean()), "ci": [lo, hi], "better": int(better.sum()),
                  "n": len(d)}
    return out


def _write(result: dict, out: Path) -> None:
    from ..experiments.records import write_csv, write_json, write_text

    write_json(out / "eval_summary.json", result)
    write_text(out / "comparison.md", format_table(result) + "\n")
    comparisons = result.get("comparisons") or {"scripted": result["stats"]}
    rows = [{"baseline": b, "horizon": h, "metric": k, "trained": s["trained"],
             "baseline_mean": s["baseline"], "diff": s["diff"], "ci_low": s["ci"][0],
             "ci_high": s["ci"][1], "better": s["better"], "n": s["n"],
             "p_value": s.get("p_value", "")}
            for b, stats in comparisons.items() for h, per in stats.items()
            for k, s in per.items()]
    write_csv(out / "comparison.csv", rows, ("baseline", "horizon", "metric", "trained",
                                             "baseline_mean", "diff", "ci_low", "ci_high",
                                             "better", "n", "p_value"))
    try:
        _plot(result, out / "comparison.png")
    except ImportError:  # the viz extra; the numbers are written
        pass


def _plot(result: dict, path: Path) -> None:
    """Final task distance per seed, learned against each baseline (one colour each), one
    panel per horizon."""
    from ..errors import require

    require("matplotlib", "viz")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hs = result["horizons"]
    names = list(result.get("comparisons") or ["scripted"])
    fig, axes = plt.subplots(1, len(hs), figsize=(3.4 * len(hs), 3.6), dpi=100, squeeze=False)
    for ax, h in zip(axes[0], hs, strict=True):
        rows = [r for r in result["per_seed"] if r["horizon"] == h]
        get = {p: np.array([r["final_task_distance"] for r in sorted(
            (r for r in rows if r["policy"] == p), key=lambda r: r["seed"])])
            for p in ("trained", *names)}
        top = max(float(v.max()) for v in get.values()) * 1.05 or 1.0
        ax.plot([0, top], [0, top], color="0.6", lw=1)
        title = [f"{h} steps"]
        for k, name in enumerate(names):
            ax.scatter(get[name], get["trained"], s=14, color=f"C{k}", label=name)
            s = result.get("comparisons", {}).get(name, result["stats"])[h][
                "final_task_distance"]
            title.append(f"vs {name} {s['diff']:+.3f} [{s['ci'][0]:+.3f}, {s['ci'][1]:+.3f}]")
        ax.set_title("\n".join(title), fontsize=8)
        ax.set_xlabel("baseline final task distance [m]")
        ax.set_ylabel("learned [m]")
        ax.set_xlim(0, top)
        ax.set_ylim(0, top)
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def scripted_return(config: TrainConfig, seeds=(0, 1, 2)) -> float:
    """Per-robot episode return of the scripted :class:`~mlccst_env.agents.TaskPolicy` in the
    training env of ``config`` (same shield, episode length and rewards), mean over ``seeds``:
    the reference line of the learning curve."""
    from ..agents import TaskPolicy
    from .adapter import make_parallel_env

    returns = []
    for seed in seeds:
        env = make_parallel_env(config).shield
        obs, _ = env.reset(seed=int(seed))
        base = env.unwrapped
        policy = TaskPolicy(base.scenario, base.obs_layout)
        total = 0.0
        while env.agents:
            u = policy.team_action(base.world)  # m/s -> the env's actions
            obs, rew, _, _, _ = env.step(base.velocity_to_action(u))
            total += float(np.mean(list(rew.values())))
        returns.append(total)
    return float(np.mean(returns))


def format_table(result: dict) -> str:
    """Markdown tables, one per baseline: per horizon and metric, both means, the paired
    difference with its interval, and on how many seeds the learned policy was better."""
    level = int(round(100 * result.get("confidence", 0.95)))
    comparisons = result.get("comparisons") or {"scripted": result["stats"]}
    tables = []
    for name, stats in comparisons.items():
        rows = [f"| steps | metric | learned | {name} | learned - {name} [{level} % CI] | "
                f"learned better |", "|---:|---|---:|---:|---|---:|"]
        for h, per in stats.items():
            for key, s in per.items():
                base = s.get("baseline", s.get(name))
                note = ""
                if "p_value" in s:  # team success: the counts and McNemar's exact test
                    note = (f" ({s['trained_count']} vs {s[f'{name}_count']} teams, McNemar "
                            f"p = {s['p_value']:.3g})")
                if "never_counts_as" in s:  # first success step: the teams never there
                    note = (f" ({s['trained_never']} vs {s[f'{name}_never']} teams never, "
                            f"counted as step {s['never_counts_as']})")
                rows.append(f"| {h} | {key} | {s['trained']:.4g} | {base:.4g} | "
                            f"{s['diff']:+.4g} [{s['ci'][0]:+.4g}, {s['ci'][1]:+.4g}]{note} | "
                            f"{s['better']} / {s['n']} |")
        tables.append("\n".join(rows))
    return "\n\n".join(tables)


class _CallableModule(types.ModuleType):
    """This module, callable as its :func:`evaluate`: importing ``training.evaluate`` (the
    module) rebinds the package's name ``evaluate`` to it, so ``from mlccst_env.training
    import evaluate`` gives this module, and calling it must still evaluate."""

    def __call__(self, *args, **kwargs):
        return evaluate(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
