"""The map generator: share of valid maps by the independent audit, and time per map.

    python benchmarks/bench_generate.py --sizes 8 16 40 --seeds 200

For every N and seed 0..S-1: ``MapGenerator(num_robots=N).draw(seed)`` is timed (wall clock
and this process's CPU time, which the other jobs of a shared machine do not inflate), then
the map is audited by :func:`mlccst_env.scenarios.audit.audit_map` (numpy geometry and a 1 cm
grid, no code shared with the generator) and read back through the loader's validation
(``scenario_from_dict``). Prints a Markdown table: valid maps, mean / p95 ms per map, mean
obstacle layouts per map and the redraw reasons; ``--json PATH`` writes the figures too.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 40])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--no-audit", action="store_true", help="time only")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    from tqdm import tqdm

    import mlccst_env
    from mlccst_env.scenarios import MapGenerator, scenario_from_dict, scenario_to_dict
    from mlccst_env.scenarios.audit import audit_map

    print(f"mlccst_env from {mlccst_env.__file__}")
    rows = []
    for n in args.sizes:
        gen = MapGenerator(num_robots=n)
        gen.draw(10_000)  # compiled kernels warm
        wall, cpu, draws, valid, bad = [], [], [], 0, []
        reasons: dict[str, int] = {}
        for seed in tqdm(range(args.seeds), desc=f"N={n}", unit="map"):
            t, c = time.perf_counter(), time.process_time()
            m = gen.draw(seed)
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            draws.append(m.draws)
            for k, v in m.redraws.items():
                reasons[k] = reasons.get(k, 0) + v
            if args.no_audit:
                continue
            problems = audit_map(m.scenario, gap=min(gen.gap, gen.door_width[0]))
            try:
                scenario_from_dict(scenario_to_dict(m.scenario))
            except Exception as exc:  # noqa: BLE001 - reported, not raised
                problems.append(f"loader: {exc}")
            if problems:
                bad.append((seed, problems))
            else:
                valid += 1
        rows.append({"num_robots": n, "maps": args.seeds,
                     "valid": None if args.no_audit else valid,
                     "wall_ms_mean": 1e3 * float(np.mean(wall)),
                     "wall_ms_p95": 1e3 * float(np.percentile(wall, 95)),
                     "cpu_ms_mean": 1e3 * float(np.mean(cpu)),
                     "layouts_mean": float(np.mean(draws)),
                     "redraws": {k: v for k, v in reasons.items() if v},
                     "invalid": bad[:5]})
    print("\n| N | maps | valid (audit + loader) | ms / map, wall: mean (p95) | ms / map, CPU "
          "| obstacle layouts / map | redraws (all maps) |")
    print("|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        v = "-" if r["valid"] is None else f"{r['valid']} ({100 * r['valid'] / r['maps']:.0f} %)"
        red = ", ".join(f"{k} {c}" for k, c in r["redraws"].items())
        print(f"| {r['num_robots']} | {r['maps']} | {v} | {r['wall_ms_mean']:.1f} "
              f"({r['wall_ms_p95']:.1f}) | {r['cpu_ms_mean']:.1f} | {r['layouts_mean']:.2f} | "
              f"{red} |")
    for r in rows:
        for seed, problems in r["invalid"]:
            print(f"N={r['num_robots']} seed {seed}: {problems}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
