"""Env steps/s of the shielded env through each framework path of docs/ecosystem.md.

One short run per path: ``MLCCSTShield(mlccst_env.parallel_env(num_robots=N,
max_cycles=EPISODE))`` (method ``mlccst``), uniform random actions, ``--steps`` env steps
timed after a short untimed warm-up, the resets at every ``max_cycles`` inside the timed part
(a framework pays them too). An "env step" is one step of the whole team (N robot actions);
in the AEC paths it is N agent turns, and the shield filters once per N turns. Paths whose
framework is not installed in this interpreter are skipped with a line saying so, so the
same script runs in the main venv and in BenchMARL's / AgileRL's own venvs:

    python docs/examples/ecosystem_speed.py                       # every path installed here
    python docs/examples/ecosystem_speed.py --paths pettingzoo torchrl --steps 500

Prints a Markdown table; a single run, so on a loaded machine a figure moves by up to 2x
between runs (docs/ecosystem.md has two runs).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import os
import sys
import time
import warnings

import numpy as np

warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")


def _shielded(n: int, episode: int):
    import mlccst_env
    from mlccst_env.wrappers import MLCCSTShield

    par = mlccst_env.parallel_env(num_robots=n, max_cycles=episode)
    return MLCCSTShield(par, method="mlccst"), par


def _timed(run, steps: int) -> float:
    """Seconds ``run(steps)`` takes (after ``run(warm)`` untimed)."""
    run(min(20, steps))
    t = time.perf_counter()
    run(steps)
    return time.perf_counter() - t


def pettingzoo(n, episode, steps):
    env, _ = _shielded(n, episode)
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def run(k):
        for _ in range(k):
            if not env.agents:
                env.reset()
            env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    return _timed(run, steps)


def gymnasium(n, episode, steps):
    import gymnasium as gym

    env = gym.make("mlccst_env/LOSCoordination-v2", num_robots=n, max_cycles=episode,
                   shield="mlccst")
    env.action_space.seed(0)
    env.reset(seed=0)

    def run(k):
        for _ in range(k):
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()
    return _timed(run, steps)


def aec(n, episode, steps):
    from pettingzoo.utils.conversions import parallel_to_aec

    env = parallel_to_aec(_shielded(n, episode)[0])
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def run(k):
        for _ in range(k * n):  # N agent turns = one env step
            if not env.agents:
                env.reset()
            _, _, term, trunc, _ = env.last()
            env.step(None if term or trunc else rng.uniform(-1, 1, 2).astype(np.float32))
    return _timed(run, steps)


def _torchrl_env(n, episode, group_map=None, aec_env=False):
    from torchrl.envs import PettingZooWrapper

    pz, par = _shielded(n, episode)
    if aec_env:
        from pettingzoo.utils.conversions import parallel_to_aec

        return PettingZooWrapper(env=parallel_to_aec(pz), use_mask=True, seed=0)
    gm = par.subgroup_map() if group_map == "subgroups" else None
    return PettingZooWrapper(env=pz, group_map=gm, return_state=True, seed=0)


def torchrl(n, episode, steps, group_map=None):
    env = _torchrl_env(n, episode, group_map)
    return _timed(lambda k: env.rollout(k, break_when_any_done=False), steps)


def torchrl_subgroups(n, episode, steps):
    return torchrl(n, episode, steps, "subgroups")


def torchrl_collector(n, episode, steps):
    import torchrl.collectors as C

    Collector = getattr(C, "Collector", None) or C.SyncDataCollector  # torchrl < 0.12

    def run(k):
        col = Collector(env, policy=None, frames_per_batch=k, total_frames=k)
        for _ in col:
            pass
        col.shutdown()
    env = _torchrl_env(n, episode)
    return _timed(run, steps)


def torchrl_aec(n, episode, steps):
    env = _torchrl_env(n, episode, aec_env=True)
    return _timed(lambda k: env.rollout(k * n, break_when_any_done=False), steps)


def sb3(n, episode, steps):
    from mlccst_env.training import TrainConfig, make_vec_env

    vec = make_vec_env(TrainConfig(num_robots=n, max_cycles=episode, n_envs=1,
                                   shield="mlccst"))
    rng = np.random.default_rng(0)
    vec.reset()

    def run(k):
        for _ in range(k):
            vec.step(rng.uniform(-1, 1, (vec.num_envs, 2)).astype(np.float32))
    return _timed(run, steps)


def agilerl(n, episode, steps):
    from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

    import mlccst_env
    from mlccst_env.wrappers import MLCCSTShield

    def make():
        return MLCCSTShield(mlccst_env.parallel_env(num_robots=n, max_cycles=episode))
    env = AsyncPettingZooVecEnv([make])  # one worker process (AgileRL's own vector env)
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def run(k):
        for _ in range(k):  # it resets a sub-env at its episode end by itself
            env.step({a: rng.uniform(-1, 1, (1, 2)).astype(np.float32) for a in env.agents})
    try:
        return _timed(run, steps)
    finally:
        env.close()


PATHS = {  # name -> (function, module it needs, what it is)
    "pettingzoo": (pettingzoo, "pettingzoo", "`MLCCSTShield(par).step` (the baseline)"),
    "gymnasium": (gymnasium, "gymnasium", "`gymnasium.make(..., shield=\"mlccst\")`"),
    "aec": (aec, "pettingzoo", "`parallel_to_aec(MLCCSTShield(par))`, N turns"),
    "torchrl": (torchrl, "torchrl", "`PettingZooWrapper` rollout, group \"robot\""),
    "torchrl-subgroups": (torchrl_subgroups, "torchrl", "the same, `subgroup_map()`"),
    "torchrl-collector": (torchrl_collector, "torchrl", "`Collector`, random policy"),
    "torchrl-aec": (torchrl_aec, "torchrl", "`PettingZooWrapper(aec, use_mask=True)`"),
    "sb3": (sb3, "stable_baselines3", "`make_vec_env(n_envs=1)`.step"),
    "agilerl": (agilerl, "agilerl", "`AsyncPettingZooVecEnv([make])`, 1 worker"),
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--paths", nargs="+", choices=sorted(PATHS), default=list(PATHS))
    p.add_argument("--num-robots", type=int, default=8)
    p.add_argument("--episode", type=int, default=250, help="max_cycles")
    p.add_argument("--steps", type=int, default=1000, help="timed env steps per path")
    p.add_argument("--aec-steps", type=int, default=100,
                   help="timed env steps of torchrl-aec (about 15x slower per step)")
    a = p.parse_args(argv)
    import mlccst_env

    print(f"N = {a.num_robots}, shield mlccst, max_cycles = {a.episode}, {a.steps} env steps "
          f"per path ({a.aec_steps} for torchrl-aec); python {sys.version.split()[0]}, "
          f"mlccst_env {mlccst_env.__version__}; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    print("\n| path | what | version | env steps/s | ms / env step |\n|---|---|---|---|---|")
    for name in a.paths:
        fn, module, what = PATHS[name]
        if importlib.util.find_spec(module) is None:
            print(f"| {name} | {what} | ({module} not installed) | | |")
            continue
        steps = a.aec_steps if name == "torchrl-aec" else a.steps
        sec = fn(a.num_robots, a.episode, steps)
        version = importlib.metadata.version(module.replace("_", "-"))
        print(f"| {name} | {what} | {module} {version} | {steps / sec:,.0f} | "
              f"{1e3 * sec / steps:.2f} |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
