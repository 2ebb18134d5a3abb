"""Learning curves of training runs that finish (issue 32): return per robot-step against
timesteps, one line per run, from each run's ``train_summary.json`` (no rollouts).

An episode's return divided by its length (episodes of 300 and 1,500 steps are drawn, so the
raw return mixes two scales), averaged over a moving window of ``--window`` episodes in the
order they ended. Writes ``--out``.png and ``--out``.csv (run, timesteps, return per step,
moving mean).

    python benchmarks/finish_curves.py L0=runs/study32/L0 L1=runs/study32/L1 \
        --out docs/images/training/finish_curves
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mlccst_env.experiments.records import write_csv
from mlccst_env.training.policy import load_summary


def curve(run: Path, window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(timesteps, return per step, its moving mean) of the run's episodes."""
    eps = load_summary(run)["episodes"]
    t = np.array([e["timesteps"] for e in eps], dtype=float)
    r = np.array([e["return"] / max(e["length"], 1) for e in eps])
    k = min(window, len(r)) or 1
    mean = np.convolve(r, np.ones(k) / k, mode="full")[:len(r)]
    mean[:k - 1] = np.cumsum(r[:k - 1]) / np.arange(1, k)
    return t, r, mean


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    ap.add_argument("--window", type=int, default=40, help="episodes per moving mean")
    ap.add_argument("--out", type=Path, required=True, help="path without suffix")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    fig, ax = plt.subplots(figsize=(7, 4))
    for spec in args.runs:
        label, _, path = spec.partition("=")
        t, r, mean = curve(Path(path), args.window)
        ax.plot(t / 1e6, mean, label=label)
        rows += [{"run": label, "timesteps": int(a), "return_per_step": float(b),
                  "moving_mean": float(c)} for a, b, c in zip(t, r, mean, strict=True)]
    ax.set_xlabel("robot-steps (millions)")
    ax.set_ylabel(f"episode return / length (mean of {args.window})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out.with_suffix(".png"), dpi=110)
    write_csv(args.out.with_suffix(".csv"), rows,
              ("run", "timesteps", "return_per_step", "moving_mean"))
    print(f"wrote {args.out.with_suffix('.png')} and .csv ({len(rows)} episodes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
