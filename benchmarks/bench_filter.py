"""Filter call cost at constant density: median and p95 of the call and of each stage.

What it measures: ``MLCCSTFilter`` (method ``mlccst``, single integrator, default knobs) on
states of the constant-density ``scale`` family, N = 8, 16, 64, 256, 1,024 by default. The
states: the seeded start of ``scale`` (``--seed``), advanced ``--settle`` filtered steps of a
saturated pull toward each robot's task target (``assign_targets``: full speed u_max until
within one second of the target), then ``--states`` consecutive states with their nominal
commands. ``scale`` needs every one of its 4 strips filled, so N = 8 is the first 8 robots of
N = 16 (its workspace, obstacles and task targets; subgroups 0 and 1) when ``load_scenario``
refuses N = 8 - the script says which.

Per N: filter construction ("setup"), the first call ("first call": JIT compilation and
caches; excluded from the statistics), ``--warmup`` calls (excluded), then about ``--calls``
timed calls cycling through the states in order (the filter's warm start sees a trajectory),
split over ``--rounds`` interleaved rounds and capped at ``--budget`` seconds per N and tree.
"call" is the wall time of ``filt(x, u_hat)``; graph / tree / QP / total are the report's
``time_graph``, ``time_tree``, ``time_qp`` (everything after the tree: rows, QP, exact check),
``time_total`` (on the compiled fast path of trees that have one, ``MLCCSTFilter.fast_path``,
graph and tree are 0 and QP is the whole kernel call; "fast path" is the share of timed calls
it answered, "-" for a tree without one). The growth exponent is log(t_1024 / t_256) / log 4
of the median call.

``--baseline REF`` measures a git ref in a worker process on the *same* states (saved by this
process, loaded there) and prints both columns and the speed-up (see ``_timing.py``).

    python benchmarks/bench_filter.py                              # N = 8 ... 1,024
    python benchmarks/bench_filter.py --baseline bccb3dd           # before / after
    python benchmarks/bench_filter.py --sizes 8 64 --calls 60 --rounds 3   # quick

Prints Markdown tables; never asserts.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import _timing as T
import numpy as np

TARGETS_MS = {8: 0.03, 64: 0.5, 1024: 25.0}  # N = 8: issue 26 (0.15 before it)
TARGET_EXPONENT = 1.1
_STATE: dict[int, dict] = {}  # per process: N -> filter, states, cursor


# ------------------------------------------------------------------------ version shims
def _limits(sc):
    """World limits: ``sc.limits`` (new layout) or ``sc.params`` (old: limits and knobs)."""
    lim = getattr(sc, "limits", None)
    return lim if lim is not None else sc.params


def _load(source_n: int):
    from mlccst_env.scenarios import load_scenario

    return load_scenario("scale", num_robots=source_n)


def _make_filter(sc, n: int):
    from mlccst_env.shield import MLCCSTFilter

    groups = np.asarray(sc.groups)[:n]
    if n == sc.num_robots and hasattr(MLCCSTFilter, "from_scenario"):
        return MLCCSTFilter.from_scenario(sc)
    if getattr(sc, "limits", None) is not None:
        try:
            return MLCCSTFilter(sc.obstacles, groups, workspace=sc.workspace, limits=sc.limits)
        except TypeError:
            pass
    return MLCCSTFilter(sc.obstacles, groups, sc.params, workspace=sc.workspace)


def _fingerprint(sc, n: int) -> list:
    obs = sc.obstacles
    verts = np.asarray(getattr(obs, "vertices", np.zeros((0, 2))), dtype=float)
    lim = _limits(sc)
    return [round(float(np.sum(sc.workspace)), 9), int(verts.shape[0]),
            round(float(verts.sum()), 9), [int(g) for g in np.asarray(sc.groups)[:n]],
            float(lim.u_max), float(lim.dt)]


# ------------------------------------------------------------------------ tasks
def source_size(n: int) -> int:
    """N itself if ``scale`` accepts it, else the next size that does (robots 0..N-1 used)."""
    m = n
    while True:
        try:
            _load(m)
            return m
        except Exception:  # ScenarioError (or ValueError in older trees): too few robots
            if m > 64 * n:
                raise
            m *= 2


def make_states(n: int, source_n: int, settle: int, count: int, seed: int, path: str) -> dict:
    """Roll the current filter forward; save ``count`` (x, u_hat) pairs to ``path`` (.npz)."""
    from mlccst_env.scenarios import assign_targets

    sc = _load(source_n)
    x_all = sc.sample_positions(np.random.default_rng(seed))
    x = x_all[:n].copy()
    targets = assign_targets(sc, x_all)[:n]
    filt = _make_filter(sc, n)
    lim = _limits(sc)
    u_max, dt = float(lim.u_max), float(lim.dt)
    xs, us = [], []
    for k in range(settle + count):
        d = targets - x
        u_hat = d * np.minimum(1.0, u_max / np.maximum(np.linalg.norm(d, axis=1), 1e-9))[:, None]
        if k >= settle:
            xs.append(x.copy())
            us.append(u_hat)
        u, _ = filt(x, u_hat)
        x = x + dt * u
    np.savez(path, x=np.array(xs), u_hat=np.array(us))
    return {"fingerprint": _fingerprint(sc, n)}


def prepare(n: int, source_n: int, path: str, warmup: int, fingerprint: list,
            budget: float) -> dict:
    """Build the filter for the saved states; time its construction and first call; warm up."""
    data = np.load(path)
    states = list(zip(data["x"], data["u_hat"], strict=True))
    sc = _load(source_n)
    t0 = time.perf_counter()
    filt = _make_filter(sc, n)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    filt(*states[0])
    first = time.perf_counter() - t0
    walls = []
    for k in range(warmup):
        x, u_hat = states[(k + 1) % len(states)]
        t0 = time.perf_counter()
        filt(x, u_hat)
        walls.append(time.perf_counter() - t0)
        if sum(walls) > budget / 4 and len(walls) >= 3:
            break  # a slow tree: a quarter of the budget is warm-up enough
    _STATE[n] = {"filt": filt, "states": states, "pos": len(walls) + 1}
    return {"setup_s": setup, "first_s": first, "warmup": len(walls),
            "est_s": T.median(walls) if walls else first,
            "same_scenario": _fingerprint(sc, n) == fingerprint}


def run(n: int, calls: int) -> dict:
    st = _STATE[n]
    filt, states = st["filt"], st["states"]
    rec: dict[str, list] = {k: [] for k in ("call", "graph", "tree", "qp", "total", "kept")}
    statuses: dict[str, int] = {}
    fp = getattr(filt, "fast_path", None)
    slow0 = sum(fp.slow_calls.values()) if fp is not None else 0
    for _ in range(calls):
        x, u_hat = states[st["pos"] % len(states)]
        st["pos"] += 1
        t0 = time.perf_counter()
        _, rep = filt(x, u_hat)
        rec["call"].append(time.perf_counter() - t0)
        rec["graph"].append(rep.time_graph)
        rec["tree"].append(rep.time_tree)
        rec["qp"].append(rep.time_qp)
        rec["total"].append(rep.time_total)
        rec["kept"].append(getattr(rep, "rows_kept", -1))
        s = str(getattr(rep, "status", "?"))
        statuses[s] = statuses.get(s, 0) + 1
    rec["statuses"] = statuses
    rec["slow"] = None if fp is None else sum(fp.slow_calls.values()) - slow0
    return rec


TASKS = {"make_states": make_states, "prepare": prepare, "run": run, "source_size": source_size}


# ------------------------------------------------------------------------ report
def _stage_table(label: str, sizes, prep, rec, sources):
    rows = []
    for n in sizes:
        r, p = rec[n], prep[n]
        ms = {k: (T.fmt(1e3 * T.median(v), 3), T.fmt(1e3 * T.p95(v), 3)) for k, v in r.items()
              if k not in ("statuses", "kept", "slow")}
        bad = sum(c for s, c in r["statuses"].items() if s != "optimal")
        rows.append([f"{n}" + ("" if sources[n] == n else f" (of {sources[n]})"),
                     len(r["call"]), p["warmup"], 1e3 * p["setup_s"], 1e3 * p["first_s"],
                     *ms["call"], *ms["total"], *ms["graph"], *ms["tree"], *ms["qp"],
                     int(np.median(r["kept"])), bad,
                     "-" if r["slow"] is None
                     else f"{100 * (1 - r['slow'] / len(r['call'])):.0f} %"])
    T.print_table(["N", "calls", "warm-up", "setup ms", "first call ms", "call median ms",
                   "call p95 ms", "total median", "total p95", "graph median", "graph p95",
                   "tree median", "tree p95", "QP median", "QP p95", "rows kept", "non-optimal",
                   "fast path"],
                  rows, title=f"### {label}: filter call, ms")


def _fmt_target(n):
    return f"<= {TARGETS_MS[n]:g}" if n in TARGETS_MS else "-"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 64, 256, 1024])
    ap.add_argument("--calls", type=int, default=300, help="timed calls per N and tree")
    ap.add_argument("--warmup", type=int, default=20, help="untimed calls after the first")
    ap.add_argument("--states", type=int, default=50, help="distinct states cycled through")
    ap.add_argument("--settle", type=int, default=20, help="filtered steps before the states")
    ap.add_argument("--budget", type=float, default=20.0,
                    help="seconds of timed calls per N and tree at most (fewer calls if slow)")
    ap.add_argument("--seed", type=int, default=0)
    T.add_common_args(ap, rounds=5)
    args = ap.parse_args(argv)
    if args._worker:
        return T.run_worker(TASKS)
    sizes = sorted(set(args.sizes))

    with T.open_targets(args, TASKS, __file__, modules=["mlccst_env.shield"]) as targets, \
            tempfile.TemporaryDirectory(prefix="bench-filter-") as tmp:
        cur = targets[0]
        sources, prep = {}, {t.label: {} for t in targets}
        print(f"\nstates: `scale`, seed {args.seed}, {args.settle} settle steps then "
              f"{args.states} states; per N ~{args.calls} calls in {args.rounds} rounds, "
              f"budget {args.budget:g} s")
        for n in sizes:
            # the size every tree builds (an older `scale` refuses N < 16): same states for all
            sources[n] = max(t.call("source_size", n=n) for t in targets)
            if sources[n] != n:
                print(f"N = {n}: a tree's `scale` refuses N = {n}; using the first {n} robots of "
                      f"N = {sources[n]} (its workspace, obstacles, targets)")
            path = str(Path(tmp) / f"states_{n}.npz")
            fp = cur.call("make_states", n=n, source_n=sources[n], settle=args.settle,
                          count=args.states, seed=args.seed, path=path)["fingerprint"]
            for t in targets:
                prep[t.label][n] = t.call("prepare", n=n, source_n=sources[n], path=path,
                                          warmup=args.warmup, fingerprint=fp,
                                          budget=args.budget)
                if not prep[t.label][n]["same_scenario"]:
                    print(f"warning: N = {n}: the {t.label} tree builds a different `scale` "
                          f"scenario (workspace / obstacles / groups / limits) than the states "
                          f"were made in")
        per_round = {}
        for t in targets:
            for n in sizes:
                est = max(prep[t.label][n]["est_s"], 1e-6)
                k = min(math.ceil(args.calls / args.rounds),
                        math.floor(args.budget / args.rounds / est))
                per_round[t.label, n] = max(k, 1)
        rec = {t.label: {n: {} for n in sizes} for t in targets}
        for r in range(args.rounds):
            for n in sizes:
                for t in T.order_for_round(targets, r):
                    out = t.call("run", n=n, calls=per_round[t.label, n])
                    dst = rec[t.label][n]
                    for key, v in out.items():
                        if key == "slow":
                            dst[key] = None if v is None else dst.get(key, 0) + v
                        elif key == "statuses":
                            st = dst.setdefault(key, {})
                            for s, c in v.items():
                                st[s] = st.get(s, 0) + c
                        else:
                            dst.setdefault(key, []).extend(v)
            print(f"round {r + 1}/{args.rounds} done, load average {T.load_average()}",
                  file=sys.stderr, flush=True)
        print(f"\nload average at the end: {T.load_average()}")

    for t in targets:
        _stage_table(t.label + (f" ({t.ref})" if t.ref else ""), sizes, prep[t.label],
                     rec[t.label], sources)
    med = {t.label: {n: 1e3 * T.median(rec[t.label][n]["call"]) for n in sizes}
           for t in targets}
    p95 = {t.label: {n: 1e3 * T.p95(rec[t.label][n]["call"]) for n in sizes} for t in targets}
    rows = []
    for n in sizes:
        row = [str(n)]
        if len(targets) > 1:
            b, c = med["baseline"][n], med["current"][n]
            row += [T.fmt(b, 3), T.fmt(c, 3), T.fmt(T.ratio(b, c), 2, "x"),
                    T.fmt(p95["baseline"][n], 3), T.fmt(p95["current"][n], 3),
                    T.fmt(T.ratio(p95["baseline"][n], p95["current"][n]), 2, "x")]
        else:
            row += [T.fmt(med["current"][n], 3), T.fmt(p95["current"][n], 3)]
        row += [_fmt_target(n), T.met(med["current"][n], TARGETS_MS[n])
                if n in TARGETS_MS else "-"]
        rows.append(row)
    if len(targets) > 1:
        head = ["N", "baseline median ms", "current median ms", "speed-up", "baseline p95 ms",
                "current p95 ms", "speed-up p95"]
    else:
        head = ["N", "median ms", "p95 ms"]
    T.print_table(head + ["target ms (median)", "met"], rows,
                  title="### Filter call (wall time of `filt(x, u_hat)`) against the targets")

    lo, hi = (256, 1024) if {256, 1024} <= set(sizes) else (sizes[-2], sizes[-1]) \
        if len(sizes) > 1 else (None, None)
    if lo is not None:
        rows = []
        for t in targets:
            e = T.growth_exponent(lo, med[t.label][lo], hi, med[t.label][hi])
            rows.append([t.label, T.fmt(med[t.label][lo], 3), T.fmt(med[t.label][hi], 3), e,
                         f"<= {TARGET_EXPONENT}" if (lo, hi) == (256, 1024) else "-",
                         T.met(e, TARGET_EXPONENT) if (lo, hi) == (256, 1024) else "-"])
        T.print_table(["tree", f"N = {lo} median ms", f"N = {hi} median ms",
                       "growth exponent", "target", "met"], rows,
                      title=f"### Growth exponent log(t_{hi} / t_{lo}) / log({hi / lo:g}) "
                            f"of the median call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
