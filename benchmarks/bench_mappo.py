"""MAPPO (TorchRL backend) training timesteps/s with the mlccst shield, N = 8.

What it measures: the package's trainer, ``mlccst_env.training.train(TrainConfig(
backend="torchrl", critic="mappo", residual=True, num_robots=8, n_envs=32, n_epochs=4,
batch_size=512, timesteps=--timesteps, progress=False, checkpoint_freq=0), out_dir=None)``
(one torch thread, the env's defaults otherwise: the setting of issue 33's profile); the figure
is the trainer's own ``summary["timesteps_per_s"]`` (robot-steps per second of wall time over
collection and updates, env and model construction excluded), after one short untimed run per
tree (numba's cache load, torch's first calls). ``--nominal escape`` trains the
residual over the deadlock-aware controller instead of the plain one.

``--baseline REF`` trains with the trainer of a git ref in a worker process, rounds
interleaved with the current tree (``_timing.py``).

    python benchmarks/bench_mappo.py                            # 131,072 timesteps per run
    python benchmarks/bench_mappo.py --baseline 1b727ff --rounds 2
    python benchmarks/bench_mappo.py --timesteps 32768 --rounds 1   # quick

The target (issue 33): at least 2x 1b727ff's timesteps/s in one run. Prints Markdown tables;
never asserts.
"""

from __future__ import annotations

import argparse
import sys

import _timing as T

TARGET_SPEEDUP = 2.0


def mappo(timesteps: int, n_envs: int, seed: int, nominal: str) -> dict:
    import torch

    from mlccst_env.training import TrainConfig, train

    torch.set_num_threads(1)
    kw = dict(backend="torchrl", critic="mappo", residual=True, num_robots=8, n_envs=n_envs,
              n_epochs=4, batch_size=512, timesteps=timesteps, progress=False,
              checkpoint_freq=0, seed=seed, torch_threads=1)
    if nominal != "task":
        kw["nominal"] = nominal
    res = train(TrainConfig(**kw), out_dir=None)
    s = res.summary
    return {"timesteps_per_s": s["timesteps_per_s"], "timesteps": s["timesteps"],
            "wall_s": s.get("wall_time_s")}


TASKS = {"mappo": mappo}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--timesteps", type=int, default=131_072,
                    help="timesteps (robot-steps) per training run")
    ap.add_argument("--n-envs", type=int, default=32, help="env copies of the batched env")
    ap.add_argument("--nominal", default="task", choices=("task", "escape"),
                    help="the controller the residual adds to")
    ap.add_argument("--seed", type=int, default=0)
    T.add_common_args(ap, rounds=1)
    args = ap.parse_args(argv)
    if args._worker:
        return T.run_worker(TASKS)
    kw = {"timesteps": args.timesteps, "n_envs": args.n_envs, "seed": args.seed,
          "nominal": args.nominal}
    with T.open_targets(args, TASKS, __file__, modules=["mlccst_env.training"]) as targets:
        res: dict = {}
        for t in targets:  # untimed: numba's cache load, torch's first calls
            t.call("mappo", **{**kw, "timesteps": 8 * args.n_envs * 64})
        for r in range(args.rounds):
            for t in T.order_for_round(targets, r):
                res.setdefault(t.label, []).append(t.call("mappo", **kw))
            print(f"round {r + 1}/{args.rounds} done, load average {T.load_average()}",
                  file=sys.stderr, flush=True)
        print(f"load average at the end: {T.load_average()}")
    rows = []
    for t in targets:
        rates = [x["timesteps_per_s"] for x in res[t.label]]
        rows.append([f"MAPPO + mlccst shield, {t.label}" + (f" ({t.ref})" if t.ref else ""),
                     f"{T.median(rates):,.0f}", f"{min(rates):,.0f}", f"{max(rates):,.0f}"])
    T.print_table(["run", "timesteps/s (median)", "min", "max"], rows,
                  title=f"### MAPPO (TorchRL), N = 8, {args.n_envs} copies, residual over "
                        f"{args.nominal}, {args.timesteps:,} timesteps, {args.rounds} rounds")
    if len(targets) > 1:
        b = [x["timesteps_per_s"] for x in res["baseline"]]
        c = [x["timesteps_per_s"] for x in res["current"]]
        up = T.median([x / y for x, y in zip(c, b, strict=True)])
        T.print_table(["run", "baseline timesteps/s", "current timesteps/s",
                       "speed-up (median of per-round ratios)", "target", "met"],
                      [["MAPPO + mlccst shield", f"{T.median(b):,.0f}", f"{T.median(c):,.0f}",
                        T.fmt(up, 2, "x"), f">= {TARGET_SPEEDUP:.0f}x",
                        T.met(up, TARGET_SPEEDUP, at_most=False)]],
                      title="### Before / after (same run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
