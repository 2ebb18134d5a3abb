"""Evaluate a set of training runs on unseen seeds and draw their curves (docs/training.md).

For every ``LABEL=RUN_DIR`` it evaluates ``final_model.zip`` (and with ``--checkpoints`` each
``checkpoints/ppo_<t>_steps.zip``) through :func:`mlccst_env.training.evaluate.evaluate` on
``--seeds`` (default 100-109, never used in training) with the run's own shield, plus the
scripted policy on the same seeds, and writes into ``--out``:

- ``study.json`` / ``study.csv``: one row per (run, model): final and mean task distance,
  steps with an intervention (fraction), collision and disconnected steps, fallbacks,
  mean perturbation, training wall time and timesteps/s;
- ``returns.png``: each run's per-robot episode return against timesteps (from
  ``train_summary.json``; the penalties are part of the return, so runs with different
  penalties are compared on the evaluation panels, not on this one);
- ``checkpoints.png`` (with ``--checkpoints``): final task distance and intervention rate of
  the checkpoints against timesteps, the scripted policy as a line.

    python benchmarks/training_study.py base=runs/a held3=runs/b --out docs/images/study
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from mlccst_env.training.evaluate import evaluate
from mlccst_env.training.ppo import load_summary

KEYS = ("final_task_distance", "mean_task_distance", "intervened_steps", "collision_steps",
        "disconnected_steps", "fallbacks", "mean_perturbation")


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
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(100, 110)))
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
    rows, scripted = [], None
    jobs = [(label, run, t, m) for label, run in runs.items()
            for t, m in _models(run, args.checkpoints)]
    for label, run, t, model in tqdm(jobs, desc="evaluate", unit="model"):
        res = evaluate(model, seeds=args.seeds, out_dir=None, animation=False, progress=False,
                       num_robots=args.num_robots)
        s = load_summary(run)
        steps = res["rollout_config"]["steps"]
        row = {"run": label, "timesteps": t, "final": model.name == "final_model.zip",
               **{k: res["mean"]["trained"][k] for k in KEYS},
               "wall_time_s": s["wall_time_s"], "timesteps_per_s": s["timesteps_per_s"]}
        row["intervened_fraction"] = row["intervened_steps"] / steps
        rows.append(row)
        if scripted is None:
            scripted = {k: res["mean"]["scripted"][k] for k in KEYS}
            scripted["intervened_fraction"] = scripted["intervened_steps"] / steps
    (args.out / "study.json").write_text(json.dumps(
        {"seeds": args.seeds, "num_robots": args.num_robots, "runs": {k: str(v) for k, v in
                                                                      runs.items()},
         "rows": rows, "scripted": scripted}, indent=2))
    with (args.out / "study.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    _figures(runs, rows, scripted, args.out, args.checkpoints)
    print("| run | timesteps | final task distance | intervened steps | collisions | "
          "disconnected | mean perturbation |\n|---|---:|---:|---:|---:|---:|---:|")
    for r in [r for r in rows if r["final"]]:
        print(f"| {r['run']} | {r['timesteps']:,} | {r['final_task_distance']:.3f} | "
              f"{r['intervened_fraction']:.1%} | {r['collision_steps']:.0f} | "
              f"{r['disconnected_steps']:.0f} | {r['mean_perturbation']:.4f} |")
    print(f"| scripted | - | {scripted['final_task_distance']:.3f} | "
          f"{scripted['intervened_fraction']:.1%} | {scripted['collision_steps']:.0f} | "
          f"{scripted['disconnected_steps']:.0f} | {scripted['mean_perturbation']:.4f} |")
    return 0


def _figures(runs, rows, scripted, out: Path, checkpoints: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mlccst_env.training.plotting import plot_learning_curves

    plot_learning_curves({label: load_summary(run) for label, run in runs.items()},
                         out / "returns.png")
    if not checkpoints:
        return
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 3.6), dpi=100)
    for k, label in enumerate(runs):
        rs = sorted((r for r in rows if r["run"] == label), key=lambda r: r["timesteps"])
        t = np.array([r["timesteps"] for r in rs], dtype=float)
        for ax, key in zip(axes, ("final_task_distance", "intervened_fraction"), strict=True):
            ax.plot(t, [r[key] for r in rs], "o-", color=f"C{k}", label=label, ms=3)
    for ax, key, name in zip(axes, ("final_task_distance", "intervened_fraction"),
                             ("final task distance (m)", "steps with an intervention"),
                             strict=True):
        ax.axhline(scripted[key], color="0.3", ls="--", lw=1.2, label="scripted")
        ax.set_xlabel("timesteps (robot-steps)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[1].axhline(0.5, color="r", ls=":", lw=1.0, label="target < 50 %")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "checkpoints.png")
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
