"""Does the paper's LOS row (Q held constant) let enforced edges become occluded?

Runs the built-in scenario with the scripted nominal policy under ``mlccst`` with the exact
next-state check switched off (``verify=False``), for each LOS row variant and margin, and
counts the enforced edges that are out of range or occluded (exact geometry) at the state the
step led to. Prints a Markdown table; never asserts.

    python benchmarks/los_derivative_check.py [--steps 1500] [--num-robots 40]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from mlccst_env import parallel_env
from mlccst_env.agents import TaskPolicy
from mlccst_env.wrappers import MLCCSTShield

warnings.filterwarnings("ignore")


def run(steps, n, dynamics, **params):
    env = MLCCSTShield(parallel_env(scenario="paper", num_robots=n, max_cycles=steps,
                                    dynamics=dynamics), method="mlccst", **params)
    env.reset(seed=0)
    base = env.unwrapped
    world, policy = base.world, TaskPolicy(base.scenario)
    broken = steps_broken = disconnected = 0
    for _ in range(steps):
        u = policy.team_action(world)
        _, _, _, _, infos = env.step(base.velocity_to_action(u))
        e = env.last_report.edges
        x = world.positions
        bad = (np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) > base.limits.r_comm) | (
            world.obstacles.segments_occluded(x[e[:, 0]], x[e[:, 1]]))
        broken += int(bad.sum())
        steps_broken += int(bad.any())
        i0 = infos[base.possible_agents[0]]
        disconnected += int(not (i0["connected"] and i0["all_subgroups_connected"]))
    return broken, steps_broken, disconnected, env.stats.backtracks


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--num-robots", type=int, default=40)
    ap.add_argument("--dynamics", default="single_integrator")
    args = ap.parse_args(argv)
    print("| LOS row | los_margin | verify | broken enforced edges | steps with one | "
          "steps LOS-disconnected | backtracks |")
    print("|---|---|---|---|---|---|---|")
    for deriv in ("paper", "exact"):
        for margin in (0.0, 1.0):
            for verify in (False, True):
                r = run(args.steps, args.num_robots, args.dynamics, los_derivative=deriv,
                        los_margin=margin, verify=verify)
                print(f"| {deriv} | {margin} | {verify} | {r[0]} | {r[1]} | {r[2]} | {r[3]} |",
                      flush=True)


if __name__ == "__main__":
    main()
