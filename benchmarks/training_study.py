"""Evaluate a set of training runs paired against the scripted policy and draw their curves
(the per-change table of docs/training.md).

For every ``LABEL=RUN_DIR`` it evaluates ``final_model.zip`` (and with ``--checkpoints`` each
``checkpoints/ppo_<t>_steps.zip``) with :func:`mlccst_env.training.evaluate.evaluate` on
``--seeds`` (default: the selection seeds, ``mlccst_env.training.seeds.SELECTION_SEEDS``; a
study chooses settings, so it must not look at the test seeds) at ``--horizons`` (default 300
and 1500 steps), with the run's own shield, and writes into ``--out``:

- ``study.json`` / ``study.csv``: one row per (run, model, horizon): learned and scripted
  means, the paired difference of the final task distance with its 95 % bootstrap interval
  and the number of seeds the learned policy was better on, the corrected fraction of
  steps, collision and disconnected steps, fallbacks, training wall time and timesteps/s;
- ``returns.png``: each run's per-robot episode return against timesteps (runs trained with
  ``--cost-limit`` left out: their returns include the Lagrangian penalty);
- ``checkpoints.png`` (with ``--checkpoints``): the paired difference of the final task
  distance of every checkpoint, per horizon.

    python benchmarks/training_study.py R1=runs/study/R1 R4=runs/study/R4 --out runs/study_table

The scripted policy is rolled out once per seed and horizon and reused for every model.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from mlccst_env.experiments.records import write_csv, write_json
from mlccst_env.training.evaluate import evaluate
from mlccst_env.training.policy import load_summary
from mlccst_env.training.seeds import SELECTION_SEEDS

COLUMNS = ("run", "timesteps", "final", "horizon", "learned", "scripted", "diff", "ci_low",
           "ci_high", "better", "n", "corrected_learned", "corrected_scripted",
           "collision_steps", "disconnected_steps", "fallbacks", "wall_time_s",
           "timesteps_per_s")


def _models(run: Path, checkpoints: bool) -> list[tuple[int, Path]]:
    total = int(load_summary(run)["timesteps"])
    out = [(total, run / "final_model.zip")]
    if checkpoints:
        for p in (run / "checkpoints").glob("ppo_*_steps.zip"):
            t = int(re.search(r"ppo_(\d+)_steps", p.name).group(1))
            if t < total:
                out.append((t, p))
    return sorted(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SELECTION_SEEDS))
    ap.add_argument("--horizons", type=int, nargs="+", default=[300, 1500])
    ap.add_argument("--checkpoints", action="store_true")
    ap.add_argument("--num-robots", type=int, default=None, help="evaluate at another N")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    runs = {}
    for item in args.runs:
        label, _, path = item.rpartition("=")  # labels may hold "=", paths do not
        if not path:
            ap.error(f"expected LABEL=RUN_DIR, got {item!r}")
        runs[label] = Path(path)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    jobs = [(label, run, t, m) for label, run in runs.items()
            for t, m in _models(run, args.checkpoints)]
    for label, run, t, model in tqdm(jobs, desc="evaluate", unit="model"):
        res = evaluate(model, seeds=args.seeds, horizons=args.horizons, out_dir=None,
                       animation=False, progress=False, num_robots=args.num_robots)
        s = load_summary(run)
        for h, per in res["stats"].items():
            d, c = per["final_task_distance"], per["intervened_fraction"]
            rows.append({
                "run": label, "timesteps": t, "final": model.name == "final_model.zip",
                "horizon": h, "learned": d["trained"], "scripted": d["scripted"],
                "diff": d["diff"], "ci_low": d["ci"][0], "ci_high": d["ci"][1],
                "better": d["better"], "n": d["n"], "corrected_learned": c["trained"],
                "corrected_scripted": c["scripted"],
                "collision_steps": per["collision_steps"]["trained"] * d["n"],
                "disconnected_steps": per["disconnected_steps"]["trained"] * d["n"],
                "fallbacks": per["fallbacks"]["trained"] * d["n"],
                "wall_time_s": s["wall_time_s"], "timesteps_per_s": s["timesteps_per_s"]})
    write_json(args.out / "study.json", {"seeds": args.seeds, "horizons": args.horizons,
                                         "num_robots": args.num_robots,
                                         "runs": {k: str(v) for k, v in runs.items()},
                                         "rows": rows})
    write_csv(args.out / "study.csv", rows, COLUMNS)
    _figures(runs, rows, args.out, args.checkpoints, args.horizons)
    print("| run | timesteps | steps | learned | scripted | learned - scripted [95 % CI] | "
          "better | corrected (learned / scripted) | collisions | disconnected |\n"
          "|---|---:|---:|---:|---:|---|---:|---:|---:|---:|")
    for r in (r for r in rows if r["final"]):
        print(f"| {r['run']} | {r['timesteps']:,} | {r['horizon']} | {r['learned']:.3f} | "
              f"{r['scripted']:.3f} | {r['diff']:+.3f} [{r['ci_low']:+.3f}, "
              f"{r['ci_high']:+.3f}] | {r['better']} / {r['n']} | "
              f"{r['corrected_learned']:.1%} / {r['corrected_scripted']:.1%} | "
              f"{r['collision_steps']:.0f} | {r['disconnected_steps']:.0f} |")
    return 0


def _figures(runs, rows, out: Path, checkpoints: bool, horizons) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mlccst_env.training.plotting import plot_learning_curves

    summaries = {label: load_summary(run) for label, run in runs.items()}
    # a --cost-limit run's return includes -lambda per corrected step (lambda grows to ~10):
    # on the same axes it hides every other curve, so it is left out of this figure
    lagrangian = [k for k, s in summaries.items() if s["config"].get("cost_limit") is not None]
    if lagrangian:
        print(f"returns.png leaves out {', '.join(lagrangian)} (their returns include the "
              f"Lagrangian penalty)")
    plot_learning_curves({k: s for k, s in summaries.items() if k not in lagrangian},
                         out / "returns.png")
    if not checkpoints:
        return
    fig, axes = plt.subplots(1, len(horizons), figsize=(4.8 * len(horizons), 3.6), dpi=100,
                             squeeze=False)
    for ax, h in zip(axes[0], horizons, strict=True):
        for k, label in enumerate(runs):
            rs = sorted((r for r in rows if r["run"] == label and r["horizon"] == h),
                        key=lambda r: r["timesteps"])
            t = np.array([r["timesteps"] for r in rs], dtype=float)
            diff = np.array([r["diff"] for r in rs])
            lo = np.array([r["ci_low"] for r in rs])
            hi = np.array([r["ci_high"] for r in rs])
            ax.plot(t, diff, "o-", color=f"C{k}", label=label, ms=3)
            ax.fill_between(t, lo, hi, color=f"C{k}", alpha=0.15)
        ax.axhline(0.0, color="0.3", ls="--", lw=1.2)
        ax.set_title(f"{h} steps", fontsize=9)
        ax.set_xlabel("timesteps (robot-steps)")
        ax.set_ylabel("learned - scripted final task distance (m)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "checkpoints.png")
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
