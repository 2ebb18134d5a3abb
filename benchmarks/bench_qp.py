"""The filter call on three state sets, with daqp and with the compiled QP solver, in one run.

What it measures: ``MLCCSTFilter`` (method ``mlccst``, single integrator, default knobs) with
``solver="auto"`` (daqp, the default) and ``solver="compiled"`` (the package's compiled dual
active set) on the same states:

- ``scale``: the constant-density ``scale`` family after 20 filtered steps of a saturated pull
  toward each robot's task target (bench_filter.py's states: ``scale`` at N itself where it
  builds N, else the first N robots of the next size that does - the script says which);
- ``cluster``: the ``paper`` scenario's seeded start squeezed toward its centroid under the
  filter (every robot within 1.5 r_safe of a neighbour where the start allows: many safety and
  range rows reach the QP), full-speed commands in uniformly random directions;
- ``random``: the ``paper`` scenario's seeded start, uniformly random commands in the speed
  disk (what an untrained RL policy sends).

The states are made once by the current tree, saved, and loaded by every tree. Per set and N,
each tree builds both filters, calls them once (JIT, caches), then in each of ``--rounds``
rounds makes ``--passes`` passes over the states in order, the two solvers interleaved call
by call. A figure is the median over every timed call of the wall time of ``filt(x, u_hat)``
("call") or of the report's ``time_qp`` ("QP stage": everything after the tree; on the
compiled fast path of trees that have one it is the whole kernel call). "max |u compiled -
u daqp|" is the largest difference of the two solvers' answers over every state (rounding:
~1e-16); "fast path" is the share of calls the compiled fast path answered (trees with one).

``--baseline REF`` measures a git ref in a worker process on the same states (rounds
interleaved A, B, B, A, ...; see ``_timing.py``), prints both trees' figures, the speed-up,
and the largest difference between the two trees' answers (fresh filters, one pass in order:
0 when the new code is bit-identical).

    python benchmarks/bench_qp.py                                  # N = 8, 16, 64
    python benchmarks/bench_qp.py --baseline 563d310               # before / after
    python benchmarks/bench_qp.py --sizes 8 --sets scale --states 50 --rounds 3   # quick

Targets (issue 26, default solver): N = 8 <= 0.03 ms on ``scale``, <= 0.06 ms on ``random``
and ``cluster``; N = 64 ``cluster`` <= 0.5 ms. Prints Markdown tables; never asserts.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import _timing as T
import bench_filter as BF
import numpy as np

SOLVERS = ("auto", "compiled")
TARGETS_MS = {("scale", 8): 0.03, ("random", 8): 0.06, ("cluster", 8): 0.06,
              ("cluster", 64): 0.5}
_STATE: dict[str, dict] = {}


# ------------------------------------------------------------------------ tasks
def _scenario(kind: str, n: int, source_n: int):
    from mlccst_env.scenarios import load_scenario

    if kind == "scale":
        return BF._load(source_n)
    return load_scenario("paper", num_robots=n)


def _make(sc, n: int, solver: str):
    from mlccst_env.shield import MLCCSTFilter

    return MLCCSTFilter(sc.obstacles, np.asarray(sc.groups)[:n], workspace=sc.workspace,
                        limits=sc.limits, solver=solver)


def make_states(kind: str, n: int, source_n: int, count: int, seed: int, path: str) -> dict:
    """Roll the current filter (daqp) forward; save ``count`` (x, u_hat) pairs to ``path``."""
    from mlccst_env.scenarios import assign_targets

    sc = _scenario(kind, n, source_n)
    rng = np.random.default_rng(seed)
    lim = sc.limits
    x_all = sc.sample_positions(rng)
    x = x_all[:n].copy()
    filt = _make(sc, n, "auto")
    xs, us = [], []
    if kind == "scale":
        targets = assign_targets(sc, x_all)[:n]
        for k in range(20 + count):
            d = targets - x
            u_hat = d * np.minimum(1.0, lim.u_max / np.maximum(
                np.linalg.norm(d, axis=1), 1e-9))[:, None]
            if k >= 20:
                xs.append(x.copy())
                us.append(u_hat)
            x = x + lim.dt * filt(x, u_hat)[0]
    else:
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
            xs.append(x.copy())
            us.append(u_hat)
            x = x + lim.dt * filt(x, u_hat)[0]
    np.savez(path, x=np.array(xs), u_hat=np.array(us))
    return {"fingerprint": BF._fingerprint(sc, n)}


def prepare(key: str, kind: str, n: int, source_n: int, path: str, fingerprint: list) -> dict:
    """Both filters on the saved states; their first calls (JIT, caches) untimed."""
    data = np.load(path)
    states = list(zip(data["x"], data["u_hat"], strict=True))
    sc = _scenario(kind, n, source_n)
    filters = {s: _make(sc, n, s) for s in SOLVERS}
    first = {}
    for s, f in filters.items():
        t0 = time.perf_counter()
        f(*states[0])
        first[s] = time.perf_counter() - t0
    _STATE[key] = {"filters": filters, "states": states, "sc": sc, "n": n}
    return {"first_s": first, "same_scenario": BF._fingerprint(sc, n) == fingerprint}


def run(key: str, passes: int) -> dict:
    st = _STATE[key]
    filters, states = st["filters"], st["states"]
    call = {s: [] for s in filters}
    qp = {s: [] for s in filters}
    diff = 0.0
    perf = time.perf_counter
    for _ in range(passes):
        for x, u_hat in states:
            got = {}
            for s, f in filters.items():
                t0 = perf()
                u, rep = f(x, u_hat)
                call[s].append(perf() - t0)
                qp[s].append(rep.time_qp)
                got[s] = u
            diff = max(diff, float(np.abs(got["compiled"] - got["auto"]).max()))
    return {"call": call, "qp": qp, "diff": diff}


def fast_share(key: str) -> dict:
    """Per solver: the share of calls the compiled fast path answered (None: no fast path)."""
    out = {}
    for s, f in _STATE[key]["filters"].items():
        fp = getattr(f, "fast_path", None)
        out[s] = None if fp is None else 1.0 - sum(fp.slow_calls.values()) / max(f.calls, 1)
    return out


def answers(key: str) -> dict:
    """Fresh filters of both solvers, one pass over the states in order: every answer."""
    st = _STATE[key]
    out = {}
    for s in SOLVERS:
        f = _make(st["sc"], st["n"], s)
        out[s] = [f(x, u_hat)[0] for x, u_hat in st["states"]]
    return out


TASKS = {"make_states": make_states, "prepare": prepare, "run": run, "fast_share": fast_share,
         "answers": answers, "source_size": BF.source_size}


# ------------------------------------------------------------------------ main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 16, 64])
    ap.add_argument("--sets", nargs="+", default=["scale", "cluster", "random"],
                    choices=["scale", "cluster", "random"])
    ap.add_argument("--states", type=int, default=100, help="distinct states per set and N")
    ap.add_argument("--passes", type=int, default=1, help="passes over the states per round")
    ap.add_argument("--seed", type=int, default=0)
    T.add_common_args(ap, rounds=3)
    args = ap.parse_args(argv)
    if args._worker:
        return T.run_worker(TASKS)
    sizes = sorted(set(args.sizes))
    configs = [(kind, n) for kind in args.sets for n in sizes]

    with T.open_targets(args, TASKS, __file__, modules=["mlccst_env.shield"]) as targets, \
            tempfile.TemporaryDirectory(prefix="bench-qp-") as tmp:
        cur = targets[0]
        print(f"\n{args.states} states per set and N, seed {args.seed}; {args.passes} pass(es) "
              f"per round, {args.rounds} rounds; solvers {', '.join(SOLVERS)} interleaved "
              f"call by call")
        prep, sources = {}, {}
        for kind, n in configs:
            key = f"{kind}{n}"
            sources[n] = sources.get(n) or max(t.call("source_size", n=n) for t in targets)
            src = sources[n] if kind == "scale" else n
            if kind == "scale" and src != n:
                print(f"scale N = {n}: a tree's `scale` refuses N = {n}; using the first {n} "
                      f"robots of N = {src}")
            path = str(Path(tmp) / f"{key}.npz")
            fp = cur.call("make_states", kind=kind, n=n, source_n=src, count=args.states,
                          seed=args.seed, path=path)["fingerprint"]
            for t in targets:
                prep[t.label, key] = t.call("prepare", key=key, kind=kind, n=n, source_n=src,
                                            path=path, fingerprint=fp)
                if not prep[t.label, key]["same_scenario"]:
                    print(f"warning: {kind} N = {n}: the {t.label} tree builds a different "
                          f"scenario than the states were made in")
        rec: dict = {}
        for r in range(args.rounds):
            for kind, n in (configs if r % 2 == 0 else configs[::-1]):
                key = f"{kind}{n}"
                for t in T.order_for_round(targets, r):
                    out = t.call("run", key=key, passes=args.passes)
                    dst = rec.setdefault((t.label, key), {"call": {}, "qp": {}, "diff": 0.0})
                    for part in ("call", "qp"):
                        for s, v in out[part].items():
                            dst[part].setdefault(s, []).extend(v)
                    dst["diff"] = max(dst["diff"], out["diff"])
            print(f"round {r + 1}/{args.rounds} done, load average {T.load_average()}",
                  file=sys.stderr, flush=True)
        share = {(t.label, f"{k}{n}"): t.call("fast_share", key=f"{k}{n}")
                 for t in targets for k, n in configs}
        cross = {}
        if len(targets) > 1:
            for kind, n in configs:
                key = f"{kind}{n}"
                a, b = (t.call("answers", key=key) for t in targets)
                cross[key] = {s: max(float(np.abs(np.asarray(p) - np.asarray(q)).max())
                                     for p, q in zip(a[s], b[s], strict=True))
                              for s in SOLVERS}
        print(f"load average at the end: {T.load_average()}")

    def ms(label, key, part, s):
        return 1e3 * T.median(rec[label, key][part][s])

    def pct(v):
        return "-" if v is None else f"{100 * v:.0f} %"

    for t in targets:
        rows = []
        for kind, n in configs:
            key = f"{kind}{n}"
            a, c = ms(t.label, key, "call", "auto"), ms(t.label, key, "call", "compiled")
            sh = share[t.label, key]
            rows.append([kind, str(n), len(rec[t.label, key]["call"]["auto"]), f"{a:.3f}",
                         f"{c:.3f}", T.fmt(T.ratio(a, c), 2, "x"),
                         f"{ms(t.label, key, 'qp', 'auto'):.3f}",
                         f"{ms(t.label, key, 'qp', 'compiled'):.3f}",
                         f"{rec[t.label, key]['diff']:.1e}", pct(sh["auto"]),
                         pct(sh["compiled"])])
        T.print_table(["states", "N", "calls", "call ms, daqp", "call ms, compiled",
                       "daqp / compiled", "QP stage ms, daqp", "QP stage ms, compiled",
                       "max abs(u compiled - u daqp)", "fast path, daqp",
                       "fast path, compiled"], rows,
                      title=f"### {t.label}" + (f" ({t.ref})" if t.ref else "") +
                            ": filter call (median)")
    if len(targets) > 1:
        rows = []
        for kind, n in configs:
            key = f"{kind}{n}"
            row = [kind, str(n)]
            for s in SOLVERS:
                b, c = ms("baseline", key, "call", s), ms("current", key, "call", s)
                row += [f"{b:.3f}", f"{c:.3f}", T.fmt(T.ratio(b, c), 2, "x")]
            row += [f"{cross[key]['auto']:.1e}", f"{cross[key]['compiled']:.1e}"]
            rows.append(row)
        T.print_table(["states", "N", "daqp before ms", "daqp after ms", "speed-up",
                       "compiled before ms", "compiled after ms", "speed-up",
                       "max abs(u after - u before), daqp", "same, compiled"], rows,
                      title="### Before / after (same run, median call)")
    rows = []
    for (kind, n), limit in TARGETS_MS.items():
        key = f"{kind}{n}"
        if (cur.label, key) in rec:
            v = ms(cur.label, key, "call", "auto")
            rows.append([kind, str(n), f"{v:.3f}", f"<= {limit:g}", T.met(v, limit)])
    if rows:
        T.print_table(["states", "N", "call ms (median, daqp)", "target ms", "met"], rows,
                      title="### Targets (issue 26, current tree, default solver)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
