"""Compiled kernels (mlccst_env.kernels) against their numpy oracles, and their cold-JIT cost.

Prints Markdown tables; never asserts. States: the seeded start of the ``scale`` family with N
robots (``sample_positions(default_rng(0))``; N = 8 uses the first 8 robots of N = 16, the
smallest ``scale`` member), its obstacles and boundary samples (spacing 0.02), the candidate
graph and spanning tree the filter builds there, and a saturated pull toward each robot's
task target as the control. Each cell is the median us per call over repeated calls.

Cold JIT: a fresh subprocess per row with ``NUMBA_CACHE_DIR`` a new empty directory calls
every warm-up entry in turn (``warmup("all")``: each kernel's first call compiles it, helpers
it shares with an earlier kernel are counted there; then the rollouts), then the same
directory again (every kernel loaded from the cache), then the whole warm-up command
``python -m mlccst_env.kernels`` on another empty directory (wall, and CPU of all its
processes: it compiles in parallel processes). ``--baseline REF`` runs the same for a git
ref (a temporary worktree), interleaved round by round, with the paired ratios.

    python benchmarks/bench_kernels.py                  # N = 8 64 256 1024, cold JIT
    python benchmarks/bench_kernels.py --sizes 64 --no-jit
    python benchmarks/bench_kernels.py --jit-only --rounds 3 --baseline main
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import _timing as T
import numpy as np
from scipy.spatial import cKDTree

from mlccst_env import kernels as K
from mlccst_env.geometry import GEOM_TOL
from mlccst_env.graph import range_edges
from mlccst_env.scenarios import assign_targets, load_scenario
from mlccst_env.shield import MLCCSTFilter
from mlccst_env.shield import barriers as B

warnings.filterwarnings("ignore")


def median_us(fn, budget=0.25, min_calls=5, max_calls=20000):
    fn()  # warm (compile / caches)
    times = []
    t_end = time.perf_counter() + budget
    while len(times) < min_calls or (time.perf_counter() < t_end and len(times) < max_calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e6 * float(np.median(times))


def case(n):
    sc = load_scenario("scale", num_robots=max(n, 16))
    x = np.ascontiguousarray(sc.sample_positions(np.random.default_rng(0))[:n])
    groups = sc.groups[:n]
    groups = np.unique(groups, return_inverse=True)[1].astype(np.int64)
    filt = MLCCSTFilter(sc.obstacles, groups, sc.params, workspace=sc.workspace)
    p = sc.params
    d = assign_targets(sc, sc.sample_positions(np.random.default_rng(0)))[:n] - x
    u = d * np.minimum(1.0, p.u_max / np.maximum(np.linalg.norm(d, axis=1), 1e-9))[:, None]
    graph = filt._candidates(x)
    tree, _ = filt._tree(x, u, graph)
    return sc, filt, x, u, graph, np.ascontiguousarray(tree, dtype=np.int64)


def time_size(n):
    """{kernel: (oracle us, kernel us)} at N = n."""
    sc, filt, x, u, graph, tree = case(n)
    p = sc.params
    obs_o = filt.obstacles
    obs = K.prepare_obstacles(obs_o)
    sgrid = K.sample_grid(filt.samples, 0.1)
    rp = K.row_params(p.r_safe, p.r_obs_samples, p.r_comm, p.gamma, p.u_max, p.range_margin,
                      p.r_wall, filt.workspace)
    vp = K.verify_params(p.r_safe, p.r_obs, p.r_wall, p.r_comm, GEOM_TOL, filt.workspace)
    box_w, verts = K.speed_args(filt.speed)
    cand = range_edges(x, p.r_comm)
    xi, xj = x[cand[:, 0]].copy(), x[cand[:, 1]].copy()
    cap = p.delta / p.clearance_fraction
    r_pt = B._point_radius(p.u_max, p.gamma, p.r_obs_samples)
    delta = graph.delta_tree
    margin = np.minimum(p.los_margin * (p.dt * p.pair_speed / delta) ** 2,
                        0.5 * p.gamma * (1.0 / p.clearance_fraction**2 - 1.0))
    exact = p.los_derivative == "exact"
    stree = filt._sample_tree
    pairs = {
        "segments_occluded": (lambda: obs_o.segments_occluded(xi, xj),
                              lambda: K.segments_occluded(xi, xj, obs)),
        "segment_clearance (cap)": (lambda: obs_o.segment_clearance(xi, xj, cap, True),
                                    lambda: K.segment_clearance(xi, xj, obs, cap, True)),
        "point_distance (cap r_obs)": (lambda: obs_o.distance(x, cap=p.r_obs),
                                       lambda: K.point_distance(x, obs, p.r_obs)),
        "pairs_within (r_comm)": (lambda: range_edges(x, p.r_comm),
                                  lambda: K.pairs_within(x, p.r_comm)),
        "points_near (obstacle-row radius)": (
            lambda: cKDTree(x).sparse_distance_matrix(stree, r_pt, output_type="ndarray"),
            lambda: K.points_near(x, sgrid, r_pt)),
        "candidate_graph (= _candidates)": (
            lambda: filt._candidates(x),
            lambda: K.candidate_graph(x, p.r_comm, obs, sgrid, True, cap,
                                      p.clearance_fraction, filt.delta_floor, p.delta)),
        "barrier_rows (= _rows)": (
            lambda: filt._rows(x, tree, graph),
            lambda: K.barrier_rows(x, tree, delta, margin, sgrid, rp, box_w, verts, True,
                                   True, exact, True)),
        "violations (= _violations)": (
            lambda: filt._violations(x, tree),
            lambda: K.violations(x, tree, obs, vp, True, True)),
        "verify_step (= _verify)": (
            lambda: filt._verify(x, u, tree),
            lambda: K.verify_step(x, u, tree, obs, vp, True, True, p.dt, p.max_backtracks)),
    }
    return {name: (median_us(oracle), median_us(kernel))
            for name, (oracle, kernel) in pairs.items()}


def kernel_table(sizes):
    rows = {}
    for n in sizes:
        for name, times in time_size(n).items():
            rows.setdefault(name, {})[n] = times
    head = " | ".join(f"N={n} oracle / kernel (x)" for n in sizes)
    print(f"| kernel | {head} |")
    print("|---|" + "---|" * len(sizes))
    for name, by_n in rows.items():
        cells = []
        for n in sizes:
            o, k = by_n[n]
            cells.append(f"{o:,.1f} / {k:,.1f} ({o / k:,.0f}x)")
        print(f"| {name} | " + " | ".join(cells) + " |")
    fused = [sum(rows[r][n][1] for r in ("candidate_graph (= _candidates)",
                                         "barrier_rows (= _rows)", "verify_step (= _verify)"))
             for n in sizes]
    print()
    print("Kernel share of one filter call (candidate_graph + barrier_rows + verify_step), us: "
          + ", ".join(f"N={n}: {f:,.1f}" for n, f in zip(sizes, fused, strict=True)))
    if 256 in sizes and 1024 in sizes:
        i, j = sizes.index(256), sizes.index(1024)
        growth = np.log(fused[j] / fused[i]) / np.log(4)
        print(f"Growth exponent 256 -> 1024 of that sum: {growth:.2f}")


COLD = """
import json, sys, time
t0 = time.perf_counter(); c0 = time.process_time()
import mlccst_env
from mlccst_env.kernels.warmup import warmup
t_import = time.perf_counter() - t0
kernels = warmup("all")
print(json.dumps({"file": mlccst_env.__file__, "import": t_import, "kernels": kernels,
                  "cpu": time.process_time() - c0}))
"""


def _cold_run(tree: Path | None, cache: str) -> dict:
    """One process of ``tree`` (None: this checkout) calling every warm-up entry in turn
    with the cache directory ``cache``: per-kernel first-call seconds, CPU seconds."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONWARNINGS="ignore")
    root = tree or Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = str(root)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", COLD], env=env, cwd=root, check=True,
                         capture_output=True, text=True).stdout.strip().splitlines()[-1]
    res = json.loads(out)
    if not res["file"].startswith(str(root)):
        raise RuntimeError(f"{root}: the run imported {res['file']}")
    res["wall"] = time.perf_counter() - t0
    return res


def _command_run(tree: Path | None, cache: str) -> tuple[float, float]:
    """Wall and CPU seconds (its processes included) of ``python -m mlccst_env.kernels``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONWARNINGS="ignore")
    root = tree or Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = str(root)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mlccst_env.kernels"], env=env, cwd=root, check=True,
                   capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def jit_table(rounds: int, baseline: str | None, repo: Path, command: bool) -> None:
    """Cold compile per kernel (one process, every warm-up entry in turn, empty cache), the
    warm load (same cache again), and the whole warm-up command; with ``baseline`` the same
    for that git ref, interleaved round by round (current, baseline, baseline, current ...)."""
    with contextlib.ExitStack() as stack:
        trees: dict[str, Path | None] = {"current": None}
        if baseline:
            trees["baseline"] = stack.enter_context(T.baseline_worktree(repo, baseline))
            print(f"baseline: {T.describe_ref(repo, baseline)}")
        runs: dict[str, list[dict]] = {k: [] for k in trees}
        for r in range(rounds):
            for label in T.order_for_round(list(trees), r):
                with tempfile.TemporaryDirectory() as d:
                    cold = _cold_run(trees[label], d)
                    warm = _cold_run(trees[label], d)
                    cold["warm"] = sum(warm["kernels"].values())
                with tempfile.TemporaryDirectory() as d:
                    cold["command"] = _command_run(trees[label], d) if command else (0.0, 0.0)
                runs[label].append(cold)
            print(f"round {r + 1}/{rounds}: " + ", ".join(
                f"{k} {sum(v[-1]['kernels'].values()):.1f} s" for k, v in runs.items())
                + f" (load {os.getloadavg()[0]:.1f})", flush=True)
    labels = list(trees)
    names: list[str] = []
    for label in labels:
        for run in runs[label]:
            names += [n for n in run["kernels"] if n not in names]

    def med(label: str, get) -> float:
        return T.median([get(run) for run in runs[label]])

    rows = []
    for name in names:
        row: list = [name]
        for label in labels:
            row.append(med(label, lambda run, name=name: run["kernels"].get(name, math.nan)))
        if baseline:
            row.append(T.fmt(T.ratio(row[2], row[1]), 2, "x"))
        rows.append(row)
    figures = {
        "total cold, one process (wall s)": lambda run: sum(run["kernels"].values()),
        "total cold, one process (CPU s)": lambda run: run["cpu"],
        "total warm (cache loads, s)": lambda run: run["warm"],
    }
    if command:
        figures["python -m mlccst_env.kernels, cold (wall s)"] = lambda run: run["command"][0]
        figures["python -m mlccst_env.kernels, cold (CPU s, all processes)"] = (
            lambda run: run["command"][1])
    for title, get in figures.items():
        row = [f"**{title}**"] + [med(label, get) for label in labels]
        if baseline:
            pairs = [T.ratio(get(a), get(b)) for a, b in
                     zip(runs["baseline"], runs["current"], strict=True)]
            row.append(T.fmt(T.median(pairs), 2, "x") + " (paired)")
        rows.append(row)
    head = ["kernel (first call, empty cache)"] + [f"{label} s" for label in labels]
    if baseline:
        head.append("baseline / current")
    T.print_table(head, rows, title=f"Cold JIT, median of {rounds} rounds (2-core machine; "
                                     "a kernel's row includes helpers first compiled there)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 64, 256, 1024])
    ap.add_argument("--no-jit", action="store_true", help="skip the cold-JIT subprocesses")
    ap.add_argument("--jit-only", action="store_true", help="only the cold-JIT table")
    ap.add_argument("--no-command", action="store_true",
                    help="skip timing the whole python -m mlccst_env.kernels")
    T.add_common_args(ap, rounds=2)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    if not args.jit_only:
        kernel_table(args.sizes)
    if not args.no_jit:
        print()
        jit_table(args.rounds, args.baseline, args.repo, not args.no_command)


if __name__ == "__main__":
    main()
