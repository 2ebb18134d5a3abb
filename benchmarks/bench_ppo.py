"""SB3 PPO timesteps/s with the mlccst shield at N = 8, beside SB3 on a zero-cost vec env.

What it measures, interleaved round by round in one process (plus the baseline worker):

- "PPO + shield": the package's trainer, ``mlccst_env.training.train(TrainConfig(num_robots=8,
  n_envs=2, timesteps=--timesteps, progress=False, checkpoint_freq=0), out_dir=None)``: one
  policy shared by the robots, the two env copies in-process (``num_cpus`` 0), every other
  setting default. The figure is the trainer's own ``summary["timesteps_per_s"]`` (timesteps
  = robot-steps, over ``model.learn`` only: env and model construction excluded).
- "ceiling": the same SB3 PPO (``mlccst_env.training.ppo._ppo_kwargs`` of that config, or a
  copy of the defaults if it is not importable: n_steps 256, batch 512, 10 epochs, 64-64 MLPs,
  log_std_init -2.3; ``device="cpu"``, the config's torch threads and seed) on a ``VecEnv``
  subclass with the trainer's observation / action spaces and ``num_envs`` (8 robots x 2
  copies = 16 slots) that returns zeros at once, truncating every slot each ``max_cycles`` steps
  as the real env does, under the same ``VecMonitor``. Its timesteps/s is what PPO itself costs
  on this machine: no shielded env can beat it.

``--baseline REF`` also trains with the trainer of a git ref in a worker process (the ceiling
depends on SB3 only and runs once per round, here; see ``_timing.py``).

    python benchmarks/bench_ppo.py                            # 16,384 timesteps per run
    python benchmarks/bench_ppo.py --baseline bccb3dd
    python benchmarks/bench_ppo.py --timesteps 4096 --rounds 1   # quick

Prints Markdown tables; never asserts.
"""

from __future__ import annotations

import argparse
import sys
import time

import _timing as T
import numpy as np

TARGET_TIMESTEPS_PER_S = 6000.0
_ZERO_CLS: list = []


def _config(num_robots: int, n_envs: int, timesteps: int, seed: int):
    from mlccst_env.training import TrainConfig

    return TrainConfig(num_robots=num_robots, n_envs=n_envs, timesteps=timesteps,
                       progress=False, checkpoint_freq=0, seed=seed)


def shielded(num_robots: int, n_envs: int, timesteps: int, seed: int) -> dict:
    from mlccst_env.training import train

    res = train(_config(num_robots, n_envs, timesteps, seed), out_dir=None)
    s = res.summary
    wrappers = s.get("shield_wrappers") or {}
    return {"timesteps_per_s": s["timesteps_per_s"], "timesteps": s["timesteps"],
            "wall_s": s.get("wall_time_s"), "team_steps": s.get("team_steps"),
            "filter_ms": wrappers.get("mean_filter_ms")}


def _zero_vec_env_class():
    """A VecEnv that costs nothing: zero observations and rewards, truncation every T steps."""
    if _ZERO_CLS:
        return _ZERO_CLS[0]
    from stable_baselines3.common.vec_env import VecEnv

    class ZeroVecEnv(VecEnv):
        def __init__(self, num_envs, observation_space, action_space, episode: int):
            super().__init__(num_envs, observation_space, action_space)
            self._obs = np.zeros((num_envs, *observation_space.shape),
                                 dtype=observation_space.dtype)
            self._rew = np.zeros(num_envs, dtype=np.float32)
            self._no = np.zeros(num_envs, dtype=bool)
            self._yes = np.ones(num_envs, dtype=bool)
            self.episode, self.t = int(episode), 0

        def reset(self):
            self.t = 0
            self.reset_infos = [{} for _ in range(self.num_envs)]
            return self._obs.copy()

        def step_async(self, actions):
            pass

        def step_wait(self):
            self.t += 1
            if self.t < self.episode:
                return self._obs.copy(), self._rew.copy(), self._no.copy(), \
                    [{} for _ in range(self.num_envs)]
            self.t = 0
            infos = [{"terminal_observation": self._obs[i].copy(), "TimeLimit.truncated": True}
                     for i in range(self.num_envs)]
            return self._obs.copy(), self._rew.copy(), self._yes.copy(), infos

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            if attr_name == "render_mode":
                return [None] * len(list(self._get_indices(indices)))
            raise AttributeError(attr_name)

        def set_attr(self, attr_name, value, indices=None):
            raise AttributeError(attr_name)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            raise AttributeError(method_name)

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(list(self._get_indices(indices)))

    _ZERO_CLS.append(ZeroVecEnv)
    return ZeroVecEnv


def _ppo_kwargs(config, num_slots: int) -> tuple[dict, str]:
    try:
        from mlccst_env.training.ppo import _ppo_kwargs as kw

        return kw(config, num_slots), "mlccst_env.training.ppo._ppo_kwargs"
    except ImportError:
        arch = list(config.net_arch)
        return ({"n_steps": config.n_steps,
                 "batch_size": min(config.batch_size, config.n_steps * num_slots),
                 "n_epochs": config.n_epochs, "learning_rate": config.learning_rate,
                 "gamma": config.gamma, "gae_lambda": config.gae_lambda,
                 "clip_range": config.clip_range, "ent_coef": config.ent_coef,
                 "vf_coef": config.vf_coef, "max_grad_norm": config.max_grad_norm,
                 "policy_kwargs": {"log_std_init": config.log_std_init,
                                   "net_arch": {"pi": arch, "vf": arch}}},
                "a copy of the trainer's defaults")


def ceiling(num_robots: int, n_envs: int, timesteps: int, seed: int) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from mlccst_env.training import make_vec_env

    config = _config(num_robots, n_envs, timesteps, seed)
    probe = make_vec_env(config)  # the trainer's vec env, only for its spaces and slots
    obs_space, act_space, slots = probe.observation_space, probe.action_space, probe.num_envs
    probe.close()
    kwargs, source = _ppo_kwargs(config, slots)
    torch.set_num_threads(config.torch_threads)
    cycles = getattr(config, "max_cycles", None) or config.max_steps  # older refs: max_steps
    env = VecMonitor(_zero_vec_env_class()(slots, obs_space, act_space, cycles))
    model = PPO("MlpPolicy", env, seed=config.seed, device="cpu", verbose=0, **kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, progress_bar=False)
    wall = time.perf_counter() - t0
    return {"timesteps_per_s": model.num_timesteps / wall, "timesteps": model.num_timesteps,
            "wall_s": wall, "slots": slots, "obs_shape": list(obs_space.shape),
            "act_shape": list(act_space.shape), "kwargs_from": source}


def versions() -> dict:
    import importlib.metadata as md

    out = {}
    for pkg in ("stable_baselines3", "torch"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


TASKS = {"shielded": shielded, "ceiling": ceiling, "versions": versions}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--timesteps", type=int, default=16_384,
                    help="PPO timesteps (robot-steps) per run; a rollout is n_steps 256 x 16 "
                         "slots = 4,096")
    ap.add_argument("--num-robots", type=int, default=8)
    ap.add_argument("--n-envs", type=int, default=2, help="env copies (in-process)")
    ap.add_argument("--seed", type=int, default=0)
    T.add_common_args(ap, rounds=3)
    args = ap.parse_args(argv)
    if args._worker:
        return T.run_worker(TASKS)
    kw = {"num_robots": args.num_robots, "n_envs": args.n_envs, "timesteps": args.timesteps,
          "seed": args.seed}

    with T.open_targets(args, TASKS, __file__, modules=["mlccst_env.training"]) as targets:
        cur = targets[0]
        vers = cur.call("versions")
        print(f"stable-baselines3 {vers['stable_baselines3']}, torch {vers['torch']}; "
              f"N = {args.num_robots}, n_envs {args.n_envs} in-process, {args.timesteps:,} "
              f"timesteps per run")
        jobs = [(t, "shielded") for t in targets] + [(cur, "ceiling")]
        res: dict = {}
        for r in range(args.rounds):
            for t, kind in (jobs if r % 2 == 0 else list(reversed(jobs))):
                res.setdefault((t.label, kind), []).append(t.call(kind, **kw))
            print(f"round {r + 1}/{args.rounds} done, load average {T.load_average()}",
                  file=sys.stderr, flush=True)
        print(f"load average at the end: {T.load_average()}")

    ceil = res[cur.label, "ceiling"]
    c0 = ceil[0]
    print(f"ceiling: zero-cost VecEnv, {c0['slots']} slots, obs {tuple(c0['obs_shape'])}, "
          f"action {tuple(c0['act_shape'])}, PPO settings from {c0['kwargs_from']}")
    ceil_rates = [c["timesteps_per_s"] for c in ceil]
    rows = []
    for t in targets:
        runs = res[t.label, "shielded"]
        rates = [x["timesteps_per_s"] for x in runs]
        frac = T.median([a / b for a, b in zip(rates, ceil_rates, strict=True)])
        fms = [x["filter_ms"] for x in runs if x.get("filter_ms") is not None]
        rows.append([f"PPO + mlccst shield, {t.label}" + (f" ({t.ref})" if t.ref else ""),
                     f"{T.median(rates):,.0f}", f"{min(rates):,.0f}", f"{max(rates):,.0f}",
                     f"{T.median(rates) / args.num_robots:,.0f}",
                     T.fmt(T.median(fms)) if fms else "-", f"{100 * frac:.0f}%",
                     f">= {TARGET_TIMESTEPS_PER_S:,.0f}",
                     T.met(T.median(rates), TARGET_TIMESTEPS_PER_S, at_most=False)])
    rows.append(["SB3 ceiling (zero-cost VecEnv)", f"{T.median(ceil_rates):,.0f}",
                 f"{min(ceil_rates):,.0f}", f"{max(ceil_rates):,.0f}",
                 f"{T.median(ceil_rates) / args.num_robots:,.0f}", "-", "100%", "-", "-"])
    T.print_table(["run", "timesteps/s (median)", "min", "max",
                   f"team steps/s ({args.n_envs} copies)",
                   "filter ms / step", "of the ceiling", "target", "met"], rows,
                  title=f"### SB3 PPO, N = {args.num_robots}, n_envs {args.n_envs}, "
                        f"{args.rounds} rounds")
    if len(targets) > 1:
        b = [x["timesteps_per_s"] for x in res["baseline", "shielded"]]
        c = [x["timesteps_per_s"] for x in res["current", "shielded"]]
        T.print_table(["run", "baseline timesteps/s", "current timesteps/s",
                       "speed-up (median of per-round ratios)", "ratio of the medians"],
                      [["PPO + mlccst shield", f"{T.median(b):,.0f}", f"{T.median(c):,.0f}",
                        T.fmt(T.median([x / y for x, y in zip(c, b, strict=True)]), 2, "x"),
                        T.fmt(T.ratio(T.median(c), T.median(b)), 2, "x")]],
                      title="### Before / after (same run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
