"""The working-set QP solver: daqp (``solver="auto"``) against the package's compiled dual
active set (``solver="compiled"``), inside the whole filter, on three state sets, in one run.

State sets (mlccst filter, single integrator, default knobs):

- ``scale``: the constant-density ``scale`` family after 20 filtered steps of a saturated pull
  toward each robot's task target (bench_filter.py's states; N = 8 is the first 8 robots of
  N = 16);
- ``cluster``: the ``paper`` scenario's seeded start squeezed toward its centroid (every
  robot within 1.5 r_safe of a neighbour where the start allows: many safety and range rows
  reach the QP), full-speed commands in uniformly random directions;
- ``random``: the ``paper`` scenario's seeded start, uniformly random commands in the speed
  disk (what an untrained RL policy sends).

Per set and N: both filters see the same (x, u_hat) pairs, interleaved call by call; the
table gives the median call and QP-stage times, the ratio, and the largest difference of the
two filters' outputs ``|u_compiled - u_daqp|`` over every state (the compiled solver is
exact up to rounding: it should be ~1e-12 or below).

    python benchmarks/bench_qp.py                      # N = 8, 16, 64
    python benchmarks/bench_qp.py --sizes 8 --states 200

Prints a Markdown table; never asserts.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np


def _states(kind: str, n: int, count: int, seed: int):
    """``(filter factory, [(x, u_hat)])`` of one state set."""
    from mlccst_env.scenarios import assign_targets, load_scenario
    from mlccst_env.shield import MLCCSTFilter

    rng = np.random.default_rng(seed)
    if kind == "scale":
        source = n if n >= 16 else 16
        sc = load_scenario("scale", num_robots=source)
        x_all = sc.sample_positions(rng)
        x, targets = x_all[:n].copy(), assign_targets(sc, x_all)[:n]
        groups = np.asarray(sc.groups)[:n]
    else:
        sc = load_scenario("paper", num_robots=n)
        x = sc.sample_positions(rng)
        groups = np.asarray(sc.groups)

    def make(solver: str):
        return MLCCSTFilter(sc.obstacles, groups, workspace=sc.workspace, limits=sc.limits,
                            solver=solver)

    lim = sc.limits
    filt = make("auto")
    out = []
    if kind == "scale":
        for k in range(20 + count):
            d = targets - x
            u_hat = d * np.minimum(1.0, lim.u_max / np.maximum(
                np.linalg.norm(d, axis=1), 1e-9))[:, None]
            if k >= 20:
                out.append((x.copy(), u_hat))
            x = x + lim.dt * filt(x, u_hat)[0]
        return make, out
    if kind == "cluster":  # pull toward the centroid under the filter until packed
        for _ in range(300):
            d = x.mean(0) - x
            gap = np.sort(np.linalg.norm(x[:, None] - x[None], axis=2), axis=1)[:, 1]
            if np.all(gap < 1.5 * lim.r_safe):
                break
            x = x + lim.dt * filt(x, lim.u_max * d / np.maximum(
                np.linalg.norm(d, axis=1, keepdims=True), 1e-9))[0]
    for _ in range(count):
        ang = rng.uniform(0, 2 * np.pi, n)
        rad = lim.u_max * (1.0 if kind == "cluster" else np.sqrt(rng.uniform(0, 1, n)))
        u_hat = np.stack([np.cos(ang), np.sin(ang)], 1) * np.atleast_1d(rad)[:, None]
        out.append((x.copy(), u_hat))
        x = x + lim.dt * filt(x, u_hat)[0]
    return make, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 64])
    ap.add_argument("--sets", nargs="+", default=["scale", "cluster", "random"],
                    choices=["scale", "cluster", "random"])
    ap.add_argument("--states", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3, help="timed passes over the states")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rows = []
    for kind in args.sets:
        for n in args.sizes:
            make, states = _states(kind, n, args.states, args.seed)
            filters = {s: make(s) for s in ("auto", "compiled")}
            for f in filters.values():  # first calls compile / warm caches
                f(*states[0])
            call = {s: [] for s in filters}
            qp = {s: [] for s in filters}
            diff = 0.0
            for _ in range(args.repeats):
                for x, u_hat in states:
                    got = {}
                    for s, f in filters.items():
                        t0 = time.perf_counter()
                        u, rep = f(x, u_hat)
                        call[s].append(time.perf_counter() - t0)
                        qp[s].append(rep.time_qp)
                        got[s] = u
                    diff = max(diff, float(np.abs(got["compiled"] - got["auto"]).max()))
            med = {s: 1e3 * float(np.median(v)) for s, v in call.items()}
            mqp = {s: 1e3 * float(np.median(v)) for s, v in qp.items()}
            rows.append((kind, n, med["auto"], med["compiled"], med["auto"] / med["compiled"],
                         mqp["auto"], mqp["compiled"], diff))
            print(f"{kind} N = {n} done", file=sys.stderr, flush=True)
    print(f"\nload average {os.getloadavg()[0]:.1f}; {args.states} states x {args.repeats} passes")
    print("| states | N | call ms, daqp | call ms, compiled | x | QP stage ms, daqp | "
          "QP stage ms, compiled | max abs(u difference) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for kind, n, a, c, x, qa, qc, d in rows:
        print(f"| {kind} | {n} | {a:.3f} | {c:.3f} | {x:.2f}x | {qa:.3f} | {qc:.3f} | {d:.1e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
