"""The filter against the paper-literal reference: how many times faster its call is.

What it measures: the median wall time of ``MLCCSTFilter`` (method ``mlccst``, single
integrator, default knobs: pruned rows, the compiled fast path, daqp) against the same
filter written as the paper states it: every barrier row in one QP (``prune=False``: all
robot pairs, all robot-sample pairs, all wall rows, every range and LOS row of the tree),
solved by a general-purpose QP solver (``solver="clarabel"``, an interior-point method), and
no exact check of the step (``verify=False``). Both run on the same states, call by call in
turn:

- ``random``: the ``paper`` scenario at N = 8, uniformly random commands in the speed disk
  (an untrained policy), rolled forward under the filter (``bench_qp.py``'s ``random`` set);
- ``task``: ``paper`` at N = 8 under the scripted task policy, shielded (the states the filter
  sees in the paper's runs; ``bench_shield.py``'s states);
- ``dense``: the constant-density ``scale`` family at N = 64 after 20 filtered steps of a
  saturated pull toward the task targets (``bench_filter.py``'s states);
- ``cluster``: ``paper`` at N = 64 squeezed into a packed cluster (every robot within
  1.5 r_safe of a neighbour), full-speed random commands (``bench_qp.py``'s ``cluster``
  set): the hardest QPs, where the working set is large.

Targets (issue 33): N = 8 (random and task) >= 300x, dense N = 64 >= 1,500x (the issue's
"dense N = 64" figure, 731x, matches the ``dense`` set here; the packed ``cluster`` is
reported against the same target). The answers of the two differ (the reference is the
unverified interior-point answer); the table prints the largest difference. Prints
Markdown; never asserts.

    python benchmarks/bench_reference.py                       # ~1-2 min
    python benchmarks/bench_reference.py --states 40 --dense-states 8
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

TARGETS = {"random": 300.0, "task": 300.0, "dense": 1500.0, "cluster": 1500.0}


def _filters(sc, n: int):
    from mlccst_env.shield import MLCCSTFilter

    groups = np.asarray(sc.groups)[:n]
    kw = dict(workspace=sc.workspace, limits=sc.limits)
    return (MLCCSTFilter(sc.obstacles, groups, **kw),
            MLCCSTFilter(sc.obstacles, groups, prune=False, verify=False, solver="clarabel",
                         **kw))


def _states(kind: str, count: int, seed: int) -> tuple:
    """(scenario, N, [(x, u_hat), ...]) of a state set (module docstring)."""
    if kind == "task":
        from bench_shield import collect_states

        base, states = collect_states(8, count, seed=seed)
        return base.scenario, 8, states
    import bench_qp

    n = 8 if kind == "random" else 64
    source = {"random": "random", "dense": "scale", "cluster": "cluster"}[kind]
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "states.npz")
        bench_qp.make_states(source, n, n, count, seed, path)
        data = np.load(path)
        states = list(zip(data["x"], data["u_hat"], strict=True))
    sc = bench_qp._scenario(source, n, n)
    return sc, n, states


def measure(kind: str, count: int, seed: int, rounds: int) -> dict:
    sc, n, states = _states(kind, count, seed)
    fast, ref = _filters(sc, n)
    fast(*states[0]), ref(*states[0])  # first calls: JIT, caches
    t_fast, t_ref, diff = [], [], 0.0
    for r in range(rounds):
        for x, u_hat in states:
            pair = []
            for f in ((fast, ref) if r % 2 == 0 else (ref, fast)):
                t0 = time.perf_counter()
                u = f(x, u_hat)[0]
                pair.append((f, time.perf_counter() - t0, u))
            got = {id(f): (t, u) for f, t, u in pair}
            t_fast.append(got[id(fast)][0])
            t_ref.append(got[id(ref)][0])
            diff = max(diff, float(np.abs(got[id(fast)][1] - got[id(ref)][1]).max()))
    fm, rm = float(np.median(t_fast)), float(np.median(t_ref))
    return {"n": n, "calls": len(t_fast), "fast_ms": 1e3 * fm, "ref_ms": 1e3 * rm,
            "ratio": rm / fm, "diff": diff}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", nargs="+", default=list(TARGETS), choices=list(TARGETS))
    ap.add_argument("--states", type=int, default=60, help="states per N = 8 set")
    ap.add_argument("--dense-states", type=int, default=12,
                    help="states of each N = 64 set (a reference call there is ~0.2-1 s)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}, rounds {args.rounds}")
    print("\n| states | N | calls | filter ms (median) | paper-literal ms (median) | x faster "
          "| target | met | max abs(u - u_ref) |")
    print("|---|---:|---:|---:|---:|---:|---|---|---:|")
    for kind in args.sets:
        count = args.states if kind in ("random", "task") else args.dense_states
        m = measure(kind, count, args.seed, args.rounds)
        target = TARGETS[kind]
        print(f"| {kind} | {m['n']} | {m['calls']} | {m['fast_ms']:.3f} | {m['ref_ms']:.1f} | "
              f"{m['ratio']:,.0f}x | >= {target:,.0f}x | "
              f"{'yes' if m['ratio'] >= target else 'no'} | {m['diff']:.2e} |", flush=True)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
