"""Filter cost at constant density (the ``scale`` family), env and training throughput.

Prints Markdown tables; never asserts. States: the seeded start of ``scale`` with N robots,
advanced ``--warmup`` filtered steps under a saturated pull toward each robot's task target,
then ``--states`` further states are timed (one filter call each).

    python benchmarks/bench_scale.py                       # N = 16 64 256 1024, all solvers
    python benchmarks/bench_scale.py --sizes 64 --solvers daqp --no-env --no-train
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import qpsolvers

from mlccst_env.scenarios import assign_targets, load_scenario
from mlccst_env.shield import MLCCSTFilter

warnings.filterwarnings("ignore")


def scale_states(n, warmup, count, seed=0):
    sc = load_scenario("scale", num_robots=n)
    x = sc.sample_positions(np.random.default_rng(seed))
    targets = assign_targets(sc, x)
    filt = MLCCSTFilter.from_scenario(sc)
    u_max, dt = sc.limits.u_max, sc.limits.dt
    states = []
    for k in range(warmup + count):
        d = targets - x
        u_hat = d * np.minimum(1.0, u_max / np.maximum(np.linalg.norm(d, axis=1), 1e-9))[:, None]
        if k >= warmup:
            states.append((x.copy(), u_hat))
        u, _ = filt(x, u_hat)
        x = x + dt * u
    return sc, states


def time_calls(sc, states, **kw):
    filt = MLCCSTFilter.from_scenario(sc, **kw)
    rec = []
    for x, u_hat in states:
        t0 = time.perf_counter()
        _, r = filt(x, u_hat)
        rec.append((r.time_graph, r.time_tree, r.time_qp, time.perf_counter() - t0,
                    r.rows_total, r.rows_kept, r.status != "optimal"))
    return np.array(rec)


def filter_table(sizes, solvers, warmup, count):
    print("| N | solver | prune | graph ms | tree ms | QP ms | total median ms | total p95 ms "
          "| ms / robot | rows total | rows kept | non-optimal |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    medians = {}
    for n in sizes:
        sc, states = scale_states(n, warmup, count)
        for solver in solvers:
            for prune in (True, False):
                if not prune and n > 64:
                    continue  # the unpruned QP has N^2/2 + N F rows: hours per call
                r = time_calls(sc, states, solver=solver, prune=prune)
                med = np.median(r[:, :4], axis=0) * 1e3
                p95 = np.percentile(r[:, 3], 95) * 1e3
                if prune:
                    medians[(n, solver)] = med[3]
                print(f"| {n} | {solver} | {'on' if prune else 'off'} | {med[0]:.2f} | "
                      f"{med[1]:.2f} | {med[2]:.2f} | {med[3]:.2f} | {p95:.2f} | "
                      f"{med[3] / n:.4f} | {int(np.median(r[:, 4]))} | "
                      f"{int(np.median(r[:, 5]))} | {int(r[:, 6].sum())} |", flush=True)
    if 256 in sizes and 1024 in sizes:
        print("\n| solver | growth exponent of total time, N = 256 -> 1024 |\n|---|---|")
        for solver in solvers:
            a, b = medians[(256, solver)], medians[(1024, solver)]
            print(f"| {solver} | {np.log(b / a) / np.log(4):.2f} |")


def env_throughput(steps=300):
    from mlccst_env import parallel_env
    from mlccst_env.agents import TaskPolicy
    from mlccst_env.wrappers import MLCCSTShield

    env = MLCCSTShield(parallel_env(scenario="paper", num_robots=40, max_cycles=steps + 1))
    env.reset(seed=0)
    base = env.unwrapped
    policy = TaskPolicy(base.scenario)
    t0 = time.perf_counter()
    for _ in range(steps):
        u = policy.team_action(base.world)
        env.step(base.velocity_to_action(u))
    rate = steps / (time.perf_counter() - t0)
    print(f"\nShielded env, paper, N = 40, scripted nominal: {rate:.0f} env steps/s "
          f"(filter {env.stats.as_dict()['mean_filter_ms']:.2f} ms/step)")


def train_throughput(timesteps=4096):
    try:
        from mlccst_env.training import TrainConfig, train
    except ImportError as exc:  # pragma: no cover
        print(f"\nSB3 training: skipped ({exc})")
        return
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        cfg = TrainConfig(num_robots=16, timesteps=timesteps, progress=False)
        t0 = time.perf_counter()
        train(cfg, out_dir=out)
        wall = time.perf_counter() - t0
    print(f"SB3 PPO training with the mlccst shield, N = 16: {timesteps / wall:.0f} agent-steps/s "
          f"({timesteps / 16 / wall:.0f} env steps/s)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 64, 256, 1024])
    ap.add_argument("--solvers", nargs="+", default=None)
    ap.add_argument("--warmup", type=int, default=30)
    ap.add_argument("--states", type=int, default=30)
    ap.add_argument("--no-env", action="store_true")
    ap.add_argument("--no-train", action="store_true")
    args = ap.parse_args(argv)
    solvers = args.solvers or [s for s in ("daqp", "clarabel", "osqp", "proxqp")
                               if s in qpsolvers.available_solvers]
    filter_table(args.sizes, solvers, args.warmup, args.states)
    if not args.no_env:
        env_throughput()
    if not args.no_train:
        train_throughput()


if __name__ == "__main__":
    main()
