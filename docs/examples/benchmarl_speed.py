"""MAPPO collection speed in BenchMARL: the PettingZooWrapper task (benchmarl_mlccst.py,
BenchMARL stacks the wrappers in a SerialEnv) against the batched env (benchmarl_batched.py,
one LOSCoordinationEnv of B copies), in one process with the same settings.

    python docs/examples/benchmarl_speed.py [--iters 4] [--frames 2048] [--batch 32 64]
                                            [--threads 2 1]

N = 8, shield mlccst, max_cycles 50, the same frames per iteration and MAPPO/MLP config for
both, no evaluation. The figures are BenchMARL's own timers (timers/collection_time, the time
of the collector's next batch; timers/iteration_time, collection + training), the first
iteration left out as warm-up. One round per torch thread count (default: torch's default,
then 1): on a busy 2-core box, 2 intra-op threads made the MLP policy's forward several times
slower than 1 (thread oversubscription), which hid the env's speed-up.
Not run in CI (BenchMARL needs its own venv, see docs/ecosystem.md).
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import benchmarl  # noqa: E402
import tensordict  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402
from benchmarl.algorithms import MappoConfig  # noqa: E402
from benchmarl.experiment import Callback, Experiment  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402
from benchmarl_batched import CONFIG, LOSCoordinationBatchedTask, experiment_config  # noqa: E402
from benchmarl_mlccst import LOSCoordinationTask  # noqa: E402


def timers(exp: Experiment, name: str) -> list[float]:
    (path,) = Path(exp.folder_name).glob(f"*/scalars/timers_{name}.csv")
    with open(path) as f:
        return [float(row[1]) for row in csv.reader(f)]


class Threads(Callback):
    """Records torch's thread count at every collected batch."""

    def __init__(self):
        super().__init__()
        self.seen: list[int] = []

    def on_batch_collected(self, batch) -> None:
        self.seen.append(torch.get_num_threads())


def run(label: str, task, num_envs: int, frames: int, iters: int, out: str,
        threads: int) -> dict:
    os.makedirs(out, exist_ok=True)
    # SerialEnv.close() (also when a SerialEnv is garbage-collected) puts torch back to
    # min(torchrl._THREAD_POOL_INIT, threads + workers): torch's count when torchrl was imported
    torchrl._THREAD_POOL_INIT = threads
    torch.set_num_threads(threads)
    seen = Threads()
    cfg = experiment_config(out, frames=frames, num_envs=num_envs, iters=iters,
                            evaluation=False)
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                     model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg,
                     callbacks=[seen])
    load0, t0 = os.getloadavg(), time.perf_counter()
    exp.run()
    wall = time.perf_counter() - t0
    coll, it = timers(exp, "collection_time")[1:], timers(exp, "iteration_time")[1:]
    res = {"label": label, "envs": num_envs, "coll_fps": frames * len(coll) / sum(coll),
           "iter_fps": frames * len(it) / sum(it), "coll_s": coll, "wall": wall,
           "load": (load0, os.getloadavg())}
    print(f"[{label}] collection {res['coll_fps']:.0f} frames/s "
          f"(per iteration {', '.join(f'{c:.2f}' for c in coll)} s), "
          f"whole iteration {res['iter_fps']:.0f} frames/s, run {wall:.0f} s, "
          f"load {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}, torch threads {set(seen.seen)}",
          flush=True)
    return res


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--iters", type=int, default=4)
    p.add_argument("--frames", type=int, default=2048)
    p.add_argument("--pz-envs", type=int, default=8)
    p.add_argument("--batch", type=int, nargs="+", default=[32, 64])
    p.add_argument("--threads", type=int, nargs="+", default=None,
                   help="torch intra-op threads, one round per value (default: torch's "
                        "default, then 1)")
    p.add_argument("--out", default="runs/benchmarl_speed")
    a = p.parse_args()
    default = torchrl._THREAD_POOL_INIT
    threads = a.threads or list(dict.fromkeys([default, 1]))
    print(f"python {platform.python_version()}, torch {torch.__version__}, torchrl "
          f"{torchrl.__version__}, tensordict {tensordict.__version__}, benchmarl "
          f"{benchmarl.__version__}, {os.cpu_count()} cpus, torch threads "
          f"{default} by default, load {os.getloadavg()}; config {CONFIG}, "
          f"{a.frames} frames/iteration, {a.iters} iterations", flush=True)
    summary = []
    for n in threads:
        results = [run(f"pettingzoo x{a.pz_envs}, {n} thr",
                       LOSCoordinationTask.LOS_COORDINATION.get_task(config=dict(CONFIG)),
                       a.pz_envs, a.frames, a.iters, a.out, n)]
        for b in a.batch:
            results.append(run(f"batched B={b}, {n} thr",
                               LOSCoordinationBatchedTask.LOS_COORDINATION.get_task(
                                   config=dict(CONFIG)), b, a.frames, a.iters, a.out, n))
        base = results[0]
        summary += [f"{r['label']}: {r['coll_fps']:.0f} vs {base['coll_fps']:.0f} "
                    f"collection frames/s, x{r['coll_fps'] / base['coll_fps']:.1f}; whole "
                    f"iteration x{r['iter_fps'] / base['iter_fps']:.1f}" for r in results[1:]]
    print("\n".join(summary))
    print(f"load average at the end {os.getloadavg()}")


if __name__ == "__main__":
    main()
