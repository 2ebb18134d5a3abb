"""Env steps per second with a new generated map per episode against one fixed map: the
batched TorchRL env (:mod:`mlccst_env.torchrl`), shielded, random actions in the action spec.

    python benchmarks/bench_random_maps.py --batch 8 --num-robots 8 --episodes 3

``scenario="random"`` (a map per reset: generation, the scene's roadmap and the filter's
set-up at every episode start) against ``scenario="random:0"`` (one map), episodes of
``--max-cycles`` steps, rounds alternating between the two (A B B A ...) so the drift of a
shared machine's load cancels in the ratio; wall clock and this process's CPU time. Prints
a Markdown table with the ratio random / fixed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def _rate(env, steps: int) -> tuple[float, float]:
    td = env.reset()
    b = int(env.batch_size.numel())
    t, c = time.perf_counter(), time.process_time()
    for _ in range(steps):
        td = env.rand_action(td)
        td = env.step_and_maybe_reset(td)[1]
    return b * steps / (time.perf_counter() - t), b * steps / (time.process_time() - c)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--num-robots", type=int, default=8)
    ap.add_argument("--max-cycles", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=3, help="episodes per copy and round")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--shield", default="mlccst")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    import mlccst_env
    from mlccst_env.torchrl import LOSCoordinationEnv

    print(f"mlccst_env from {mlccst_env.__file__}")
    envs = {name: LOSCoordinationEnv(num_envs=args.batch, num_robots=args.num_robots,
                                     shield=args.shield, scenario=name,
                                     max_cycles=args.max_cycles)
            for name in ("random:0", "random")}
    for e in envs.values():
        e.set_seed(0)
        _rate(e, 20)  # warm: kernels compiled, first maps drawn
    got: dict[str, list] = {k: [] for k in envs}
    order = ["random:0", "random"]
    for r in range(args.rounds):
        for name in (order if r % 2 == 0 else order[::-1]):
            got[name].append(_rate(envs[name], args.episodes * args.max_cycles))
    wall = {k: float(np.median([w for w, _ in v])) for k, v in got.items()}
    cpu = {k: float(np.median([c for _, c in v])) for k, v in got.items()}
    print(f"\nB = {args.batch}, N = {args.num_robots}, shield {args.shield}, episodes of "
          f"{args.max_cycles} steps, median of {args.rounds} rounds")
    print("\n| scenario | env steps/s (wall) | env steps/s (CPU) |\n|---|---:|---:|")
    for k in order:
        print(f"| `{k}` | {wall[k]:.0f} | {cpu[k]:.0f} |")
    print(f"| ratio random / fixed | {wall['random'] / wall['random:0']:.2f} | "
          f"{cpu['random'] / cpu['random:0']:.2f} |")
    for e in envs.values():
        e.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
