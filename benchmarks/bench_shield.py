"""Median / p95 ms per filter call (graph, tree, QP, total) and row counts.

States come from a scripted, shielded rollout of the built-in ``paper`` scenario (so they are
the states the filter really sees), then every filter configuration is timed on the same
states. Prints a Markdown table; never asserts.

    python benchmarks/bench_shield.py [--sizes 16 32 40 64] [--states 60] [--solvers clarabel]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
from bench_scale import time_calls  # same directory: one timing loop for both scripts

from mlccst_env import parallel_env
from mlccst_env.agents import TaskPolicy
from mlccst_env.wrappers import MLCCSTShield

warnings.filterwarnings("ignore")


def collect_states(n, count, stride=5, scenario="paper", seed=0):
    env = MLCCSTShield(parallel_env(scenario=scenario, num_robots=n, max_cycles=count * stride))
    env.reset(seed=seed)
    base = env.unwrapped
    policy = TaskPolicy(base.scenario)
    states = []
    for k in range(count * stride):
        u = policy.team_action(base.world)
        if k % stride == 0:
            states.append((base.world.positions.copy(), u.copy()))
        env.step(base.velocity_to_action(u))
    return base, states


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 40, 64])
    ap.add_argument("--states", type=int, default=60)
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--solvers", nargs="+", default=["daqp"])
    args = ap.parse_args(argv)
    print("| N | solver | prune | graph ms | tree ms | QP ms | total ms (median) | total p95 "
          "| rows total | rows kept | non-optimal |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in args.sizes:
        base, states = collect_states(n, args.states, scenario=args.scenario)
        for solver in args.solvers:
            for prune in (True, False):
                r = time_calls(base.scenario, states, solver=solver, prune=prune)
                med = np.median(r[:, :4], axis=0) * 1e3
                p95 = np.percentile(r[:, 3], 95) * 1e3
                print(f"| {n} | {solver} | {'on' if prune else 'off'} | {med[0]:.2f} | "
                      f"{med[1]:.2f} | {med[2]:.2f} | {med[3]:.2f} | {p95:.2f} | "
                      f"{int(np.median(r[:, 4]))} | {int(np.median(r[:, 5]))} | "
                      f"{int(r[:, 6].sum())} |", flush=True)


if __name__ == "__main__":
    main()
