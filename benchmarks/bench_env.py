"""Env steps/s through the PettingZoo parallel API: raw, shielded, and MPE2 in the same run.

What it measures: ``env.step(actions)`` of ``mlccst_env.parallel_env(num_robots=N)`` (default
scenario unless ``--scenario``), raw and wrapped in ``MLCCSTShield(env, method="mlccst")``, at
N = 8 and 40, beside MPE2 ``simple_spread_v4.parallel_env(N=8, continuous_actions=True)`` (the
``bench`` extra: ``pip install -e '.[bench]'``). Actions are uniform random inside each
agent's action space (whatever its bounds: m/s or [-1, 1]), drawn from a seeded generator into
a pool of ``--pool`` joint actions before timing and cycled. Episodes are ``--episode`` steps
for every env; at an episode end the env is reset *outside* the timed part (resets are counted
and their mean cost printed). Each round runs every configuration for ``--seconds`` of timed
steps, after ``--warmup`` untimed steps at construction; a figure is the median over rounds,
and each ratio (vs MPE2 N = 8, current vs baseline) the median of the per-round ratios. "filter
ms / step" is the shield's own mean ``time_total`` per step.

``--baseline REF`` runs the mlccst configurations of a git ref in a worker process, interleaved
with the current tree (MPE2 runs once, in this process; see ``_timing.py``).

    python benchmarks/bench_env.py                           # N = 8 and 40, raw / shielded
    python benchmarks/bench_env.py --baseline bccb3dd        # before / after
    python benchmarks/bench_env.py --sizes 8 --seconds 0.3 --rounds 3   # quick
    python benchmarks/bench_env.py --sizes 8 --controller escape --no-mpe   # escape residual

Prints Markdown tables; never asserts.
"""

from __future__ import annotations

import argparse
import inspect
import sys
import time

import _timing as T
import numpy as np

# (kind, N) -> at least this many times MPE2's N = 8 steps/s
TARGETS_X_MPE = {("raw", 8): 20.0, ("shielded", 8): 10.0, ("shielded", 40): 4.0}  # issue 33
_ENVS: dict[str, dict] = {}


# ------------------------------------------------------------------------ version shims
def _episode_kwarg() -> str:
    """``max_steps`` (today) or ``max_cycles`` (a later rename), from the signatures."""
    import mlccst_env
    from mlccst_env import los_coordination_v0 as v0

    for f in (mlccst_env.parallel_env, getattr(v0, "raw_env", None)):
        if f is None:
            continue
        try:
            params = inspect.signature(f).parameters
        except (TypeError, ValueError):
            continue
        for name in ("max_cycles", "max_steps"):
            if name in params:
                return name
    return "max_steps"


#: ``--controller``: the env options of a residual over a nominal controller (its scripted
#: command observed, the progress clock, the hold near the regions), or none
CONTROLLERS = {"none": {},
               "task": {"scripted": True, "progress_clock": True, "hold_in_region": True},
               "escape": {"scripted": True, "progress_clock": True, "hold_in_region": True,
                          "nominal": "escape"}}


def _make_mlccst(n: int, episode: int, shielded: bool, scenario: str | None,
                 info_level: str = "full", controller: str = "none"):
    import mlccst_env

    kw: dict = {"num_robots": n, **CONTROLLERS[controller]}
    if scenario:
        kw["scenario"] = scenario
    if info_level != "full":  # a tree without the option refuses it: not for old baselines
        kw["info_level"] = info_level
    name = _episode_kwarg()
    try:
        env = mlccst_env.parallel_env(**kw, **{name: episode})
    except TypeError:  # the signature said **kwargs only and guessed wrong
        other = "max_cycles" if name == "max_steps" else "max_steps"
        env = mlccst_env.parallel_env(**kw, **{other: episode})
    if shielded:
        from mlccst_env.wrappers import MLCCSTShield

        env = MLCCSTShield(env, method="mlccst")
    return env


def _make_mpe(n: int, episode: int):
    from mpe2 import simple_spread_v4

    return simple_spread_v4.parallel_env(N=n, continuous_actions=True, max_cycles=episode)


# ------------------------------------------------------------------------ tasks
def mpe_available() -> str | None:
    try:
        import mpe2

        return str(getattr(mpe2, "__version__", "?"))
    except ImportError:
        return None


def prepare(key: str, kind: str, n: int, episode: int, seed: int, pool: int, warmup: int,
            scenario: str | None, info_level: str = "full", controller: str = "none") -> dict:
    t0 = time.perf_counter()
    if kind == "mpe":
        env = _make_mpe(n, episode)
    else:
        env = _make_mlccst(n, episode, kind == "shielded", scenario, info_level, controller)
    env.reset(seed=seed)
    build = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    agents = list(env.possible_agents)
    spaces = [env.action_space(a) for a in agents]
    low = np.stack([np.broadcast_to(s.low, s.shape) for s in spaces])
    high = np.stack([np.broadcast_to(s.high, s.shape) for s in spaces])
    draws = rng.uniform(low, high, size=(pool, *low.shape)).astype(spaces[0].dtype)
    actions = [{a: draws[k, i] for i, a in enumerate(agents)} for k in range(pool)]
    st = {"env": env, "actions": actions, "k": 0, "seed": seed}
    _ENVS[key] = st
    _steps(st, warmup, timed=False)
    if hasattr(env, "reset_stats"):
        env.reset_stats()
    return {"build_s": build, "agents": len(agents),
            "box": f"[{float(low.min()):g}, {float(high.max()):g}]^{low.shape[-1]}",
            "episode_kwarg": "max_cycles" if kind == "mpe" else _episode_kwarg()}


def _steps(st: dict, limit: float, timed: bool) -> dict:
    """Step until ``limit`` seconds of stepping (timed) or ``limit`` steps (warm-up)."""
    env, actions = st["env"], st["actions"]
    pool = len(actions)
    busy = reset_t = 0.0
    steps = resets = 0
    perf = time.perf_counter
    while (busy < limit) if timed else (steps < limit):
        a = actions[st["k"] % pool]
        st["k"] += 1
        t0 = perf()
        _, _, term, trunc, _ = env.step(a)
        busy += perf() - t0
        steps += 1
        if not env.agents or all(term[k] or trunc[k] for k in a):
            # every agent done (truncated): reset outside the timed part
            t0 = perf()
            st["seed"] += 1
            env.reset(seed=st["seed"])
            reset_t += perf() - t0
            resets += 1
    return {"steps": steps, "seconds": busy, "resets": resets, "reset_s": reset_t}


def run(key: str, seconds: float) -> dict:
    return _steps(_ENVS[key], seconds, timed=True)


def shield_stats(key: str) -> dict | None:
    env = _ENVS[key]["env"]
    stats = getattr(env, "stats", None)
    if stats is None:
        return None
    try:
        d = stats.as_dict()
    except AttributeError:
        return None
    return {k: d.get(k) for k in ("steps", "mean_filter_ms", "intervened_fraction")}


TASKS = {"prepare": prepare, "run": run, "shield_stats": shield_stats,
         "mpe_available": mpe_available}


# ------------------------------------------------------------------------ main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 40], help="team sizes N")
    ap.add_argument("--scenario", default=None, help="mlccst scenario (default: the env's)")
    ap.add_argument("--info-level", default="full", choices=("full", "basic"),
                    help="the env's info_level (basic: no lambda2 infos; trees since "
                         "2026-12-24 only)")
    ap.add_argument("--controller", default="none", choices=tuple(CONTROLLERS),
                    help="the mlccst env's options of a residual over this nominal controller "
                         "(scripted block, progress clock, hold_in_region; escape: "
                         "nominal='escape')")
    ap.add_argument("--seconds", type=float, default=1.0,
                    help="timed stepping per configuration and round")
    ap.add_argument("--episode", type=int, default=300, help="episode length of every env")
    ap.add_argument("--pool", type=int, default=1000, help="pre-generated joint actions")
    ap.add_argument("--warmup", type=int, default=20, help="untimed steps after construction")
    ap.add_argument("--mpe-n", type=int, default=8, help="MPE2 simple_spread N")
    ap.add_argument("--no-mpe", action="store_true", help="skip MPE2 (and the ratios)")
    ap.add_argument("--seed", type=int, default=0)
    T.add_common_args(ap, rounds=5)
    args = ap.parse_args(argv)
    if args._worker:
        return T.run_worker(TASKS)

    with T.open_targets(args, TASKS, __file__, modules=["mlccst_env.wrappers"]) as targets:
        cur = targets[0]
        mpe_version = None if args.no_mpe else cur.call("mpe_available")
        if not args.no_mpe and mpe_version is None:
            print("MPE2 not installed (pip install -e '.[bench]' or pip install mpe2): "
                  "no MPE2 column, no ratios")
        configs = [(kind, n) for n in sorted(set(args.sizes)) for kind in ("raw", "shielded")]
        jobs = [(t, kind, n) for kind, n in configs for t in targets]
        if mpe_version is not None:
            jobs.append((cur, "mpe", args.mpe_n))
        info = {}
        for t, kind, n in jobs:
            key = f"{kind}{n}"
            info[t.label, kind, n] = t.call("prepare", key=key, kind=kind, n=n,
                                            episode=args.episode, seed=args.seed,
                                            pool=args.pool, warmup=args.warmup,
                                            scenario=args.scenario,
                                            info_level=args.info_level,
                                            controller=args.controller)
        kwarg = ", ".join(f"{t.label} {info[(t.label, *configs[0])]['episode_kwarg']}="
                          for t in targets)
        print(f"\nrandom actions in the action space (seed {args.seed}, pool {args.pool}); "
              f"episodes of {args.episode} steps ({kwarg}, MPE2 max_cycles=), "
              f"resets excluded from the timing; {args.seconds:g} s per configuration and "
              f"round")
        rates: dict = {}
        resets: dict = {}
        for r in range(args.rounds):
            order = list(configs) + ([("mpe", args.mpe_n)] if mpe_version is not None else [])
            if r % 2:
                order.reverse()
            for kind, n in order:
                for t in (T.order_for_round(targets, r) if kind != "mpe" else [cur]):
                    out = t.call("run", key=f"{kind}{n}", seconds=args.seconds)
                    rates.setdefault((t.label, kind, n), []).append(out["steps"] / out["seconds"])
                    acc = resets.setdefault((t.label, kind, n), [0, 0.0, 0])
                    acc[0] += out["resets"]
                    acc[1] += out["reset_s"]
                    acc[2] += out["steps"]
            print(f"round {r + 1}/{args.rounds} done, load average {T.load_average()}",
                  file=sys.stderr, flush=True)
        stats = {(t.label, kind, n): t.call("shield_stats", key=f"{kind}{n}")
                 for t, kind, n in jobs if kind == "shielded"}
        print(f"load average at the end: {T.load_average()}")

    mpe_rates = rates.get((cur.label, "mpe", args.mpe_n))
    for t in targets:
        rows = []
        for kind, n in configs + ([("mpe", args.mpe_n)] if mpe_rates else []):
            if kind == "mpe" and t is not cur:
                continue
            key = (t.label, kind, n)
            rr = rates[key]
            x_mpe = (T.median([a / b for a, b in zip(rr, mpe_rates, strict=True)])
                     if mpe_rates and kind != "mpe" else None)
            target = TARGETS_X_MPE.get((kind, n))
            st = stats.get(key)
            res = resets[key]
            name = {"raw": "mlccst raw", "shielded": "mlccst shielded",
                    "mpe": f"MPE2 simple_spread_v4 {mpe_version}"}[kind]
            rows.append([name, str(n), info[key]["box"], *(f"{v:,.0f}" for v in
                                                          (T.median(rr), min(rr), max(rr))),
                         res[2], f"{res[0]} ({1e3 * res[1] / res[0]:.2f} ms)" if res[0] else "0",
                         T.fmt(st["mean_filter_ms"]) if st else "-",
                         T.fmt(x_mpe, 2, "x"), f">= {target:g}x" if target else "-",
                         T.met(x_mpe, target, at_most=False) if target and x_mpe else "-"])
        T.print_table(["env", "N", "action box", "steps/s (median)", "min", "max", "steps",
                       "resets (mean ms)", "filter ms / step", "x MPE2 N = 8", "target",
                       "met"], rows,
                      title=f"### {t.label}" + (f" ({t.ref})" if t.ref else "") +
                            ": env steps/s, parallel API")
    if len(targets) > 1:
        rows = []
        for kind, n in configs:
            b = rates["baseline", kind, n]
            c = rates["current", kind, n]
            rows.append([f"mlccst {kind}", str(n), f"{T.median(b):,.0f}", f"{T.median(c):,.0f}",
                         T.fmt(T.median([x / y for x, y in zip(c, b, strict=True)]), 2, "x"),
                         T.fmt(T.ratio(T.median(c), T.median(b)), 2, "x")])
        T.print_table(["env", "N", "baseline steps/s", "current steps/s",
                       "speed-up (median of per-round ratios)", "ratio of the medians"], rows,
                      title="### Before / after (same run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
