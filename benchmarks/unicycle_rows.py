"""How the filter protects unicycle bodies: the task cost of each ``unicycle_rows`` construction.

Prints a Markdown table (final D_ave, mean perturbation, fallbacks, body violations by exact
geometry, filter ms/step) for every construction on every scenario and seed asked for; the
README's "Unicycles" table is the ``paper``, seed 0 row of a run of this script.

    python benchmarks/unicycle_rows.py                      # paper, seed 0, 1,500 steps
    python benchmarks/unicycle_rows.py --scenarios paper narrow_doors concave --seeds 1 2 3
"""

from __future__ import annotations

import argparse

import numpy as np

from mlccst_env.experiments import RolloutConfig, run_rollout
from mlccst_env.geometry import GEOM_TOL
from mlccst_env.scenarios import load_scenario
from mlccst_env.shield.params import UNICYCLE_ROWS


def body_violations(traj, sc) -> int:
    """Steps x (pairs closer than r_safe, bodies within r_obs, enforced edges broken)."""
    lim, obs = sc.limits, sc.obstacles
    total = 0
    for t in range(1, len(traj["bodies"])):
        c = traj["bodies"][t]
        d = np.linalg.norm(c[:, None] - c[None], axis=2) + 9 * np.eye(len(c))
        total += int((d < lim.r_safe - GEOM_TOL).sum() // 2)
        total += int((obs.distance(c) < lim.r_obs - GEOM_TOL).sum())
        e = traj["tree_edges"][t - 1]
        e = e[(e >= 0).all(axis=1)]
        total += int((np.linalg.norm(c[e[:, 0]] - c[e[:, 1]], axis=1)
                      > lim.r_comm + GEOM_TOL).sum())
        total += int(obs.segments_occluded(c[e[:, 0]], c[e[:, 1]]).sum())
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["paper"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--rows", nargs="+", default=list(UNICYCLE_ROWS), choices=UNICYCLE_ROWS)
    args = ap.parse_args()
    print("| scenario | seed | unicycle_rows | final D_ave [m] | mean perturbation | fallbacks |"
          " body violations | filter ms/step |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.scenarios:
        sc = load_scenario(name)
        for seed in args.seeds:
            for rows in args.rows:
                cfg = RolloutConfig(scenario=name, dynamics="unicycle", steps=args.steps,
                                    seed=seed, animation=False, params={"unicycle_rows": rows})
                res = run_rollout(cfg, progress=False)
                a = res.summary["aggregates"]
                print(f"| {name} | {seed} | {rows} | {a['final_task_distance']:.3f} | "
                      f"{a['mean_perturbation']:.4f} | {a['fallbacks']} | "
                      f"{body_violations(res.trajectory, sc)} | {a['mean_filter_ms']:.1f} |",
                      flush=True)


if __name__ == "__main__":
    main()
