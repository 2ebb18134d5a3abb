"""The scripted policy under each shield method on generated maps (docs/results.md).

    python benchmarks/generated_maps.py --seeds 0:100 --sizes 8 40 --methods mlccst \\
        --steps 1500 --out runs/generated_maps           # appends to generated_maps.csv
    python benchmarks/generated_maps.py --report --out runs/generated_maps

One rollout per (method, N, dynamics, seed) on ``scenario="random"`` with that seed, i.e. the
generated map ``random:SEED`` (``mlccst_env.scenarios.generate``) and its start; the rows go
to ``OUT/generated_maps.csv`` as they finish, and a rerun skips the rows already there, so
the sweep can be stopped and resumed. ``--report`` (also run at the end of a sweep) writes
``generated_maps.json`` (per method, N, dynamics: maps, collision steps, LOS-disconnected
steps, fallbacks, final task distance, team success, final D_ave under 5 cm; over every
rollout, and paired: only the maps every method of that N and dynamics ran),
``generated_maps.md`` (both tables) and ``generated_maps.png`` (the paired one). Collisions
and disconnections are the rollout metrics: exact geometry on the robots' bodies
(``World.connectivity``).

Two task figures per rollout: ``team_success``, the package's one definition
(``mlccst_env.world.success``: every robot within 1 cm of its task region after the
last step, as the rollout summary and ``mlccst eval`` report it), and ``near_sites``: the
final *mean* task distance D_ave below ``NEAR_DISTANCE`` (5 cm) with no collision and no
disconnected step, which the tables of docs/results.md (measured before ``team_success``
was a column) report. A CSV written before has the second under its old name ``success`` and no
``team_success``: ``--report`` reads it (team success shown as "-"), a sweep does not append
to it (another ``--out``).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

COLUMNS = ("method", "num_robots", "dynamics", "seed", "steps", "collision_steps",
           "disconnected_steps", "fallbacks", "final_task_distance", "min_robot_distance",
           "min_obstacle_distance", "mean_filter_ms", "team_success", "first_success_step",
           "near_sites", "wall_s")
#: ``near_sites``: the final D_ave (m) below which (with no collision and no disconnected
#: step) a team counts as near its sites; not team success (module docstring)
NEAR_DISTANCE = 0.05
DYNAMICS = ("single_integrator", "unicycle")


def run(args) -> None:
    from tqdm import tqdm

    from mlccst_env.experiments import RolloutConfig, run_rollout
    from mlccst_env.experiments.seeds import parse_seeds

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "generated_maps.csv"
    done = set()
    if path.exists():
        with path.open() as fh:
            reader = csv.DictReader(fh)
            if tuple(reader.fieldnames or ()) != COLUMNS:
                raise SystemExit(f"{path} has other columns (written by an older version: "
                                 f"'success' is now 'near_sites', beside 'team_success'); "
                                 f"sweep into another --out, --report still reads it")
            done = {(r["method"], int(r["num_robots"]), r["dynamics"], int(r["seed"]),
                     int(r["steps"])) for r in reader}
    jobs = [(m, n, d, s) for m in args.methods for n in args.sizes for d in args.dynamics
            for s in parse_seeds(args.seeds) if (m, n, d, s, args.steps) not in done]
    new = not path.exists()
    with path.open("a", newline="") as fh:
        w = csv.DictWriter(fh, COLUMNS)
        if new:
            w.writeheader()
        for m, n, d, s in tqdm(jobs, desc="rollouts", unit="run"):
            t = time.perf_counter()
            cfg = RolloutConfig(scenario="random", num_robots=n, method=m, dynamics=d,
                                steps=args.steps, seed=s, animation=False)
            a = run_rollout(cfg, progress=False).summary["aggregates"]
            near = (a["final_task_distance"] < NEAR_DISTANCE and a["collision_steps"] == 0
                    and a["disconnected_steps"] == 0)
            w.writerow({"method": m, "num_robots": n, "dynamics": d, "seed": s,
                        "steps": args.steps, "collision_steps": a["collision_steps"],
                        "disconnected_steps": a["disconnected_steps"],
                        "fallbacks": a["fallbacks"],
                        "final_task_distance": a["final_task_distance"],
                        "min_robot_distance": a["min_robot_distance"],
                        "min_obstacle_distance": a["min_obstacle_distance"],
                        "mean_filter_ms": a["mean_filter_ms"],
                        "team_success": int(a["team_success"]),
                        "first_success_step": a["first_success_step"] or "",  # "": never
                        "near_sites": int(near), "wall_s": time.perf_counter() - t})
            fh.flush()


def _table(groups: dict) -> list[dict]:
    order = {"mlccst": 0, "fixed": 1, "mccst": 2, "none": 3}
    table = []
    for (m, n, d, steps), rs in sorted(groups.items(),
                                       key=lambda kv: (kv[0][1], kv[0][2], order.get(
                                           kv[0][0], 9), kv[0][3])):
        def col(k, rs=rs):
            return np.array([float(r[k]) for r in rs])
        table.append({
            "method": m, "num_robots": n, "dynamics": d, "steps": steps, "maps": len(rs),
            "seeds": sorted(int(r["seed"]) for r in rs),
            "collision_steps": int(col("collision_steps").sum()),
            "maps_with_collision": int((col("collision_steps") > 0).sum()),
            "disconnected_steps": int(col("disconnected_steps").sum()),
            "maps_disconnected": int((col("disconnected_steps") > 0).sum()),
            "fallbacks": int(col("fallbacks").sum()),
            "maps_with_fallback": int((col("fallbacks") > 0).sum()),
            "final_task_distance_mean": float(col("final_task_distance").mean()),
            "final_task_distance_median": float(np.median(col("final_task_distance"))),
            "team_success_rate": (float(col("team_success").mean())
                                  if all("team_success" in r for r in rs) else None),
            "near_sites_rate": float(np.mean([float(r.get("near_sites", r.get("success")))
                                              for r in rs])),
            "min_robot_distance": float(col("min_robot_distance").min()),
            "min_obstacle_distance": float(col("min_obstacle_distance").min()),
            "mean_wall_s": float(col("wall_s").mean())})
    return table


def _markdown(table: list[dict]) -> list[str]:
    lines = ["| N | dynamics | method | maps x steps | collision steps (maps) | "
             "LOS-disconnected steps (maps) | fallbacks (maps) | final D_ave mean / median "
             "[m] | team success | final D_ave < 5 cm, safe |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for g in table:
        team = g["team_success_rate"]
        lines.append(
            f"| {g['num_robots']} | {g['dynamics'].replace('_', ' ')} | {g['method']} | "
            f"{g['maps']} x {g['steps']} | {g['collision_steps']} ({g['maps_with_collision']}) "
            f"| {g['disconnected_steps']} ({g['maps_disconnected']}) | {g['fallbacks']} "
            f"({g['maps_with_fallback']}) | {g['final_task_distance_mean']:.3f} / "
            f"{g['final_task_distance_median']:.3f} | "
            f"{'-' if team is None else f'{100 * team:.0f} %'} | "
            f"{100 * g['near_sites_rate']:.0f} % |")
    return lines


def report(out: Path) -> dict:
    """``all``: every row by (method, N, dynamics, steps); ``paired``: per (N, dynamics,
    steps) only the seeds every method of it ran, so the methods are compared on the same
    maps."""
    with (out / "generated_maps.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["method"], int(r["num_robots"]), r["dynamics"], int(r["steps"])),
                          []).append(r)
    common: dict[tuple, set] = {}
    for (_m, n, d, steps), rs in groups.items():
        seeds = {int(r["seed"]) for r in rs}
        common[(n, d, steps)] = common.get((n, d, steps), seeds) & seeds
    paired = {k: [r for r in rs if int(r["seed"]) in common[k[1:]]]
              for k, rs in groups.items()}
    every, same = _table(groups), _table(paired)
    (out / "generated_maps.json").write_text(json.dumps(
        {"near_distance": NEAR_DISTANCE, "all": every, "paired": same}, indent=2))
    text = ["All rollouts:", "", *_markdown(every), "",
            "Paired (per N and dynamics, the maps every method ran):", "", *_markdown(same)]
    (out / "generated_maps.md").write_text("\n".join(text) + "\n")
    _figure(same, out / "generated_maps.png")
    print("\n".join(text))
    return {"all": every, "paired": same}


def _figure(table: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("maps_with_collision", "maps with a collision"),
            ("maps_disconnected", "maps with a LOS disconnection"),
            ("final_task_distance_mean", "mean final D_ave [m]"),
            ("team_success_rate", "team success (every robot within 1 cm)"),
            ("near_sites_rate", "final D_ave < 5 cm, safe")]
    keys = [(k, title) for k, title in keys if any(g[k] is not None for g in table)]
    labels = [f"{g['method']}\nN={g['num_robots']}\n{g['dynamics'][:4]}" for g in table]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.8))
    colors = {"mlccst": "tab:red", "fixed": "tab:orange", "mccst": "tab:blue",
              "none": "tab:gray"}
    for ax, (k, title) in zip(axes, keys, strict=True):
        ax.bar(range(len(table)), [g[k] for g in table],
               color=[colors.get(g["method"], "k") for g in table])
        ax.set_xticks(range(len(table)), labels, fontsize=6)
        ax.set_title(title, fontsize=9)
    fig.suptitle("scripted policy on generated maps random:SEED, the same maps for every method "
                 "of an N and dynamics", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="0:100",
                   help="map seeds: LO:HI (HI excluded), LO-HI (HI included), one seed, or a "
                        "comma list of those (mlccst maps' syntax)")
    p.add_argument("--sizes", nargs="+", type=int, default=[8, 40])
    p.add_argument("--methods", nargs="+", default=["mlccst", "fixed", "mccst", "none"])
    p.add_argument("--dynamics", nargs="+", default=list(DYNAMICS), choices=DYNAMICS)
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--out", default="runs/generated_maps")
    p.add_argument("--report", action="store_true", help="only (re)write the report")
    args = p.parse_args(argv)
    if not args.report:
        run(args)
    report(Path(args.out))


if __name__ == "__main__":
    main()
