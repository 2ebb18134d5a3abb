"""The deadlock-aware scripted controller against the plain one (docs/results.md, issue 32).

    python benchmarks/escape_study.py --seeds test --out runs/escape_study       # the report
    python benchmarks/escape_study.py --seeds selection --variants \\
        '{"no_gap": {"slot_gap": 0.0}, "hub": {"mode": "hub"}}' --out runs/escape_select

For each set (``paper`` at N = 8 and N = 16, generated maps ``random:S`` at N = 8, where seed S
plays map S) and each seed, one 1,500-step rollout of the plain ``TaskPolicy``
(``scripted``) and of ``EscapePolicy`` (``escape``, and every ``--variants`` entry: a name and
its ``EscapePolicy`` keyword arguments) under the mlccst shield, through the code behind
``mlccst eval`` (``training.evaluate.policy_rows``: the same rollouts, figures and team
success). Per set and horizon (300, 1,500) the paired statistics of each controller against
the plain one (``paired_stats``: the mean difference with its 95 % bootstrap interval over
seeds, team success counts with McNemar's exact test, first success step with "never" as
h + 1) and the safety totals (collision steps, LOS-disconnected steps, fallbacks).

Writes ``OUT/escape_rows.csv`` (one row per set, policy, seed, horizon), ``escape_study.json``
(the statistics), ``escape_study.md`` (the table docs/results.md shows) and
``escape_study.png`` (final task distance per seed, escape against plain, and team success
per set). Seeds: ``test`` (2000-2039, what the docs report; nothing was chosen on them),
``selection`` (1000-1019, where the settings were chosen) or the package's seed syntax.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

SETS = (("paper", 8), ("paper", 16), ("random", 8))
HORIZONS = (300, 1500)
KEYS = ("final_task_distance", "team_success", "first_success_step", "collision_steps",
        "disconnected_steps", "fallbacks")


def run(args) -> dict:
    from tqdm import tqdm

    from mlccst_env.agents import EscapePolicy
    from mlccst_env.cli.training import parse_seeds
    from mlccst_env.experiments import RolloutConfig
    from mlccst_env.experiments.records import write_csv, write_json, write_text
    from mlccst_env.scenarios import load_scenario
    from mlccst_env.training.evaluate import paired_stats, policy_rows

    seeds = parse_seeds(args.seeds)
    variants = json.loads(args.variants) if args.variants else {}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sets = [s for s in SETS if f"{s[0]}{s[1]}" in args.sets]
    rows, stats = [], {}
    bar = tqdm(total=len(sets) * len(seeds), desc="escape study", unit="seed")
    for scenario, n in sets:
        name = f"{scenario}{n}"
        base = RolloutConfig(scenario=scenario, num_robots=n, method="mlccst",
                             steps=max(HORIZONS), animation=False)
        sc = load_scenario("paper" if scenario == "random" else scenario, n)
        policies: dict = {"scripted": None, "escape": None}
        policies.update({v: EscapePolicy(sc, **kw) for v, kw in variants.items()})
        set_rows = []
        for seed in seeds:  # one seed at a time: the bar moves, a stop loses one seed
            set_rows += policy_rows(base, [seed], policies, HORIZONS)
            bar.update()
        for r in set_rows:
            r["set"] = name
        rows += set_rows
        stats[name] = {p: paired_stats(set_rows, HORIZONS, 0.95, "scripted", p)
                       for p in policies if p != "scripted"}
    bar.close()
    safety = {}  # per set, policy and horizon: collision / disconnected steps, fallbacks
    for r in rows:
        key = f"{r['set']}/{r['policy']}/{r['horizon']}"
        tot = safety.setdefault(key, [0, 0, 0])
        for k, name in enumerate(("collision_steps", "disconnected_steps", "fallbacks")):
            tot[k] += int(r[name])
    result = {"seeds": list(seeds), "horizons": list(HORIZONS), "variants": variants,
              "stats": stats, "safety": safety}
    write_csv(out / "escape_rows.csv", rows, ("set", "policy", "seed", "horizon",
                                              *sorted(k for k in rows[0]
                                                      if k not in ("set", "policy", "seed",
                                                                   "horizon"))))
    write_json(out / "escape_study.json", result)
    write_text(out / "escape_study.md", table(result) + "\n")
    try:
        plot(rows, result, out / "escape_study.png")
    except ImportError:  # matplotlib: the viz extra
        pass
    return result


def table(result: dict) -> str:
    """The docs' table: per set, policy and horizon, final D_ave (mean, paired difference
    with the plain policy and its interval), team success (counts, McNemar p), the first
    success step's paired difference ("never" counted as h + 1) and the safety totals."""

    def safe(name: str, policy: str, h) -> str:
        return ", ".join(str(v) for v in result["safety"][f"{name}/{policy}/{h}"])

    lines = ["| set | policy | steps | final D_ave [m] | - plain [95 % CI] | team success "
             "(plain) | McNemar p | first success step, - plain [95 % CI] | collision steps, "
             "disconnected steps, fallbacks (plain) |",
             "|---|---|---:|---:|---|---:|---:|---|---|"]
    for name, per in result["stats"].items():
        for policy, by_h in per.items():
            for h, s in by_h.items():
                d, ok, first = (s["final_task_distance"], s["team_success"],
                                s["first_success_step"])
                lines.append(
                    f"| {name} | {policy} | {h} | {d['trained']:.3f} (plain {d['scripted']:.3f})"
                    f" | {d['diff']:+.3f} [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}] | "
                    f"{ok['trained_count']} / {ok['n']} ({ok['scripted_count']}) | "
                    f"{ok['p_value']:.2g} | {first['diff']:+.0f} [{first['ci'][0]:+.0f}, "
                    f"{first['ci'][1]:+.0f}] | {safe(name, policy, h)} "
                    f"({safe(name, 'scripted', h)}) |")
    return "\n".join(lines)


def plot(rows: list[dict], result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(result["stats"])
    h = max(result["horizons"])
    fig, axes = plt.subplots(1, len(sets) + 1, figsize=(3.3 * (len(sets) + 1), 3.4), dpi=100)
    for ax, name in zip(axes, sets, strict=False):
        get = {p: np.array([r["final_task_distance"] for r in sorted(
            (r for r in rows if r["set"] == name and r["policy"] == p and r["horizon"] == h),
            key=lambda r: r["seed"])]) for p in ("scripted", "escape")}
        top = max(float(get["scripted"].max()), float(get["escape"].max()), 0.05) * 1.05
        ax.plot([0, top], [0, top], color="0.6", lw=1)
        ax.scatter(get["scripted"], get["escape"], s=14)
        s = result["stats"][name]["escape"][h]["final_task_distance"]
        ax.set_title(f"{name}, {h} steps\nescape - plain {s['diff']:+.3f} "
                     f"[{s['ci'][0]:+.3f}, {s['ci'][1]:+.3f}] m", fontsize=8)
        ax.set_xlabel("plain final D_ave [m]")
        ax.set_ylabel("escape final D_ave [m]")
    ax = axes[-1]
    width = 0.38
    x = np.arange(len(sets))
    for k, p in enumerate(("scripted", "escape")):
        vals = [result["stats"][n]["escape"][h]["team_success"][
            "scripted_count" if p == "scripted" else "trained_count"] for n in sets]
        ax.bar(x + (k - 0.5) * width, vals, width, label={"scripted": "plain"}.get(p, p))
    ax.set_xticks(x, sets)
    ax.set_ylabel(f"teams home at {h} steps (of {len(result['seeds'])})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="test", help="test, selection, or seeds (0:20, 0-19)")
    p.add_argument("--sets", nargs="+", default=[f"{s}{n}" for s, n in SETS],
                   help="subsets of paper8 paper16 random8")
    p.add_argument("--variants", default="",
                   help="JSON {name: EscapePolicy keyword arguments} to run beside the default")
    p.add_argument("--out", default="runs/escape_study")
    res = run(p.parse_args())
    print(table(res))


if __name__ == "__main__":
    main()
