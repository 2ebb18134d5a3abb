"""Env steps per second through TorchRL: the batched env (:mod:`mlccst_env.torchrl`, B copies,
tensors in and out) beside the PettingZoo route (``PettingZooWrapper`` over the parallel env),
raw and shielded, N = 8, random actions in the action spec, and VMAS's ``navigation`` with as
many agents on the CPU as the anchor (the ``bench`` extra; its ratio is to the raw
``PettingZooWrapper``), measured in one run.

    python benchmarks/bench_torchrl.py --seconds 3 --batch 1 8 64

An env step is one step of one copy (a batched step of B copies counts B). Prints a Markdown
table with the ratio of each path to ``PettingZooWrapper``'s.
"""

from __future__ import annotations

import argparse
import sys
import time

import torch


def _rate(env, seconds: float) -> float:
    td = env.reset()
    steps, t0 = 0, time.perf_counter()
    b = max(int(env.batch_size.numel()), 1)
    while time.perf_counter() - t0 < seconds:
        td = env.rand_action(td)
        td = env.step_and_maybe_reset(td)[1]
        steps += b
    return steps / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--num-robots", type=int, default=8)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    from torchrl.envs import PettingZooWrapper

    import mlccst_env
    from mlccst_env.torchrl import LOSCoordinationEnv
    from mlccst_env.wrappers import MLCCSTShield

    rows = []
    for shield in (None, "mlccst"):
        par = mlccst_env.parallel_env(num_robots=args.num_robots, max_cycles=300)
        env = par if shield is None else MLCCSTShield(par, method=shield)
        base = _rate(PettingZooWrapper(env=env, seed=0), args.seconds)
        rows.append(("PettingZooWrapper", 1, shield, base, 1.0))
        for b in args.batch:
            e = LOSCoordinationEnv(num_envs=b, num_robots=args.num_robots, shield=shield,
                                   max_cycles=300)
            e.set_seed(0)
            r = _rate(e, args.seconds)
            rows.append(("mlccst_env.torchrl", b, shield, r, r / base))
    try:  # the anchor: VMAS navigation, batched on the CPU, unshielded (the bench extra)
        from torchrl.envs.libs.vmas import VmasEnv

        base = next(r for p, _, sh, r, _ in rows if p == "PettingZooWrapper" and sh is None)
        for b in args.batch:
            vm = VmasEnv("navigation", num_envs=b, n_agents=args.num_robots,
                         continuous_actions=True, device="cpu", max_steps=300)
            r = _rate(vm, args.seconds)
            rows.append(("VMAS navigation (anchor)", b, None, r, r / base))
    except ImportError:
        print("VMAS not installed (pip install -e '.[bench]'): no anchor row", file=sys.stderr)
    print("| path | B | shield | env steps/s | x PettingZooWrapper (same shield) |\n"
          "|---|---:|---|---:|---:|")
    for path, b, shield, r, x in rows:
        print(f"| {path} | {b} | {shield or 'raw'} | {r:,.0f} | {x:.1f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
