"""Compiled kernels (mlccst_env.kernels) against their numpy oracles, and their cold-JIT cost.

Prints Markdown tables; never asserts. States: the seeded start of the ``scale`` family with N
robots (``sample_positions(default_rng(0))``; N = 8 uses the first 8 robots of N = 16, the
smallest ``scale`` member), its obstacles and boundary samples (spacing 0.02), the candidate
graph and spanning tree the filter builds there, and a saturated pull toward each robot's
task target as the control. Each cell is the median us per call over repeated calls.

Cold JIT: a fresh subprocess per row with ``NUMBA_CACHE_DIR`` a new empty directory (every
kernel compiled), then the same directory again (every kernel loaded from the cache).

    python benchmarks/bench_kernels.py                  # N = 8 64 256 1024, cold JIT
    python benchmarks/bench_kernels.py --sizes 64 --no-jit
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np
from scipy.spatial import cKDTree

from mlccst_env import kernels as K
from mlccst_env.graph import range_edges
from mlccst_env.scenarios import assign_targets, load_scenario
from mlccst_env.shield import MLCCSTFilter
from mlccst_env.shield import barriers as B
from mlccst_env.shield.filter import GEOM_TOL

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
import time
t0 = time.perf_counter(); c0 = time.process_time()
from mlccst_env.kernels.warmup import warmup
t_import = time.perf_counter() - t0
f = warmup("filter")
t_filter = sum(f.values())
a = warmup("all")
t_rest = sum(a.values()) - sum(a[k] for k in f)
print(t_import, t_filter, t_rest, time.process_time() - c0)
"""


def jit_table(repeats):
    print("| cache | import s | first filter call (3 kernels) s | all other kernels s "
          "| total wall s | total CPU s |")
    print("|---|---|---|---|---|---|")
    for r in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            env = dict(os.environ, NUMBA_CACHE_DIR=d)
            for label in ("empty (cold compile)", "warm (on-disk cache)"):
                t0 = time.perf_counter()
                out = subprocess.run([sys.executable, "-c", COLD], env=env, check=True,
                                     capture_output=True, text=True).stdout.split()
                wall = time.perf_counter() - t0
                imp, filt, rest, cpu = (float(v) for v in out)
                print(f"| {label} (run {r + 1}) | {imp:.2f} | {filt:.2f} | {rest:.2f} "
                      f"| {wall:.2f} | {cpu:.2f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 64, 256, 1024])
    ap.add_argument("--no-jit", action="store_true", help="skip the cold-JIT subprocesses")
    ap.add_argument("--jit-repeats", type=int, default=2)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    kernel_table(args.sizes)
    if not args.no_jit:
        print()
        jit_table(args.jit_repeats)


if __name__ == "__main__":
    main()
