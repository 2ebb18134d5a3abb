"""Env steps/s through TorchRL: the batched env beside the PettingZoo route and VMAS, one run.

What it measures: copy-steps per second of ``mlccst_env.torchrl.LOSCoordinationEnv`` (B copies,
tensors in and out; B = 1, 64, 1,024 by default), raw and shielded (``shield="mlccst"``), beside
``PettingZooWrapper`` over ``mlccst_env.parallel_env`` (raw, and wrapped in
``MLCCSTShield(method="mlccst")``), N = 8, and TorchRL's ``VmasEnv("navigation")`` with as many
agents and the same B on the CPU as the anchor (the ``bench`` extra). A batched step of B
copies counts B env steps. Every env does the same thing in the timed loop:
``td = env.rand_action(td); td = env.step_and_maybe_reset(td)[1]`` (random actions in the
action spec; episodes of ``--episode`` steps; TorchRL's auto-reset of the copies that ended
is inside the timing), one torch thread, seeded with ``--seed``. Each configuration is built
once, stepped ``--warmup`` seconds untimed (at least 2 steps: the first pays JIT compilation
and caches), then ``--seconds`` of timed stepping per round (at least one step); a figure is
the median over ``--rounds`` rounds and each ratio (x PettingZooWrapper of the same tree and
shield, x VMAS at the same B, after / before) the median of the per-round ratios.

``--baseline REF`` runs the mlccst configurations of a git ref in a worker process, rounds
interleaved with the current tree (A, B, B, A, ...); VMAS does not depend on the tree and
runs once per round, in this process (see ``_timing.py``).

    python benchmarks/bench_torchrl.py                              # B = 1, 64, 1,024
    python benchmarks/bench_torchrl.py --baseline 563d310           # before / after
    python benchmarks/bench_torchrl.py --batch 64 --seconds 0.5 --rounds 3   # quick

``--variants`` adds shielded B = 64 rows of the batched env with unicycle bodies
(``dynamics="unicycle"``) and with a new generated map per episode (``scenario="random"``),
each against the single-integrator one-map shielded rate of the same tree and run. The
per-episode-map row pays for its maps at the resets (every copy's episode ends on the same
step here), so read it from runs whose timed stepping spans several episodes: at about 90
batched steps/s, ``--seconds 2 --rounds 3`` is about two episodes of 300 steps, and a quick
``--seconds 0.3 --rounds 1`` run may see no reset at all (it then shows the stepping alone:
0.73x in one such run, against 0.51x over two episodes). ``--variants random_ahead`` (by
name; trees with the batched env's ``map_workers``) is the per-episode-map row with each
copy's next map made ahead by one worker process (the second core); ``--variants escape``
the residual over the deadlock-aware controller (``nominal="escape"``, its stall clock and
``hold_in_region``), reported without a target.

The targets (issues 26 and 33, N = 8): at B = 64 shielded >= 3x VMAS and >= 50x the shielded
PettingZooWrapper, raw >= 10x VMAS; the copy-steps/s at B = 1,024 no lower than at B = 64;
unicycle shielded >= 0.5x and a new map per episode >= 0.8x the single-integrator one-map
shielded rate. Prints Markdown tables; never asserts.
"""

from __future__ import annotations

import argparse
import sys
import time

import _timing as T

_ENVS: dict[str, dict] = {}
TARGET_B = 64
TARGETS = {("shielded", "vmas"): 3.0, ("shielded", "pzw"): 50.0, ("raw", "vmas"): 10.0}
#: shielded variants of the batched env (B = 64): their env options and target against the
#: single-integrator one-map shielded rate
VARIANTS = {"unicycle": ({"dynamics": "unicycle"}, 0.5), "random": ({"scenario": "random"}, 0.8),
            "random_ahead": ({"scenario": "random", "map_workers": 1}, 0.8),
            # the residual over the deadlock-aware controller (issue 32's training env: its
            # stall history, plan and holds on arrays, envs.batch_nominal); no target
            "escape": ({"scripted": True, "nominal": "escape", "progress_clock": True,
                        "hold_in_region": True}, None)}
#: the variants run by default (``random_ahead``, the next maps made by a worker process,
#: needs a tree with ``map_workers``: ask for it by name)
DEFAULT_VARIANTS = ("unicycle", "random")


# ------------------------------------------------------------------------ tasks
def versions() -> dict:
    import torch
    import torchrl

    try:
        import vmas

        vm = str(getattr(vmas, "__version__", "?"))
    except ImportError:
        vm = None
    return {"torch": torch.__version__, "torchrl": torchrl.__version__, "vmas": vm}


def _build(path: str, b: int, shield: str | None, n: int, episode: int,
           info_level: str = "full", variant: str | None = None):
    if path == "vmas":
        from torchrl.envs.libs.vmas import VmasEnv

        return VmasEnv("navigation", num_envs=b, n_agents=n, continuous_actions=True,
                       device="cpu", max_steps=episode)
    import mlccst_env

    if path == "pzw":
        from torchrl.envs import PettingZooWrapper

        par = mlccst_env.parallel_env(num_robots=n, max_cycles=episode)
        if shield is not None:
            from mlccst_env.wrappers import MLCCSTShield

            par = MLCCSTShield(par, method=shield)
        return PettingZooWrapper(env=par)
    from mlccst_env.torchrl import LOSCoordinationEnv

    extra = {} if info_level == "full" else {"info_level": info_level}
    if variant is not None:
        extra.update(VARIANTS[variant][0])
    return LOSCoordinationEnv(num_envs=b, num_robots=n, shield=shield, max_cycles=episode,
                              **extra)


def _steps(st: dict, limit: float, min_steps: int) -> dict:
    env, td, b = st["env"], st["td"], st["b"]
    steps = 0
    perf = time.perf_counter
    t0 = perf()
    while steps < min_steps or perf() - t0 < limit:
        td = env.rand_action(td)
        td = env.step_and_maybe_reset(td)[1]
        steps += 1
    wall = perf() - t0
    st["td"] = td
    return {"steps": steps * b, "seconds": wall}


def prepare(key: str, path: str, b: int, shield: str | None, n: int, episode: int, seed: int,
            warmup: float, info_level: str = "full", variant: str | None = None) -> dict:
    """Build one configuration, reset it, step ``warmup`` seconds untimed."""
    import torch

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    env = _build(path, b, shield, n, episode, info_level, variant)
    env.set_seed(seed)
    td = env.reset()
    build = time.perf_counter() - t0
    st = {"env": env, "td": td, "b": max(int(env.batch_size.numel()), 1)}
    t0 = time.perf_counter()
    _steps(st, 0.0, 1)
    first = time.perf_counter() - t0
    _steps(st, warmup, 1)
    _ENVS[key] = st
    compiled = getattr(env, "batch_shield", None) is not None
    return {"build_s": build, "first_step_s": first, "b": st["b"], "batch_shield": compiled,
            "slow0": _slow_count(env)}


def _slow_count(env) -> int | None:
    bs = getattr(env, "batch_shield", None)
    return None if bs is None else int(sum(_slow(bs).values()))


def _slow(bs) -> dict:
    """The batch step's slow-call counts (trees before 2026-12-24: its fast path's)."""
    return bs.slow_calls if hasattr(bs, "slow_calls") else bs.fast.slow_calls


def run(key: str, seconds: float) -> dict:
    return _steps(_ENVS[key], seconds, 1)


def slow_calls(key: str) -> dict | None:
    """Copy-steps of the compiled batch step that took the Python path, by reason."""
    bs = getattr(_ENVS[key]["env"], "batch_shield", None)
    return None if bs is None else dict(_slow(bs))


TASKS = {"versions": versions, "prepare": prepare, "run": run, "slow_calls": slow_calls}


# ------------------------------------------------------------------------ report
def _name(path: str) -> str:
    return {"pzw": "PettingZooWrapper", "batched": "`LOSCoordinationEnv`",
            "vmas": "VMAS `navigation`"}.get(path, f"`LOSCoordinationEnv` ({path})")


def _per_round(a: list, b: list) -> float:
    return T.median([x / y for x, y in zip(a, b, strict=True)])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024], help="B values")
    ap.add_argument("--num-robots", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=1.0,
                    help="timed stepping per configuration and round (at least one step)")
    ap.add_argument("--warmup", type=float, default=0.5,
                    help="untimed stepping after construction, seconds (at least 2 steps)")
    ap.add_argument("--episode", type=int, default=300, help="episode length of every env")
    ap.add_argument("--no-vmas", action="store_true", help="skip VMAS (and its ratios)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", nargs="*", default=list(DEFAULT_VARIANTS),
                    choices=list(VARIANTS),
                    help="shielded B = 64 variants of the batched env (none: --variants)")
    ap.add_argument("--info-level", default="full", choices=("full", "basic"),
                    help="the batched env's info_level (basic: no lambda2 infos; both trees "
                         "must have the option)")
    T.add_common_args(ap, rounds=3)
    args = ap.parse_args(argv)
    if args._worker:
        return T.run_worker(TASKS)
    n, batches = args.num_robots, sorted(set(args.batch))

    with T.open_targets(args, TASKS, __file__, modules=["mlccst_env.torchrl"]) as targets:
        cur = targets[0]
        ver = cur.call("versions")
        use_vmas = not args.no_vmas and ver["vmas"] is not None
        if not args.no_vmas and not use_vmas:
            print("VMAS not installed (pip install -e '.[bench]'): no anchor, no VMAS ratios")
        print(f"torch {ver['torch']} (1 thread), torchrl {ver['torchrl']}, vmas {ver['vmas']}; "
              f"N = {n}, episodes of {args.episode} steps, seed {args.seed}; "
              f"{args.seconds:g} s per configuration and round, {args.warmup:g} s warm-up")
        configs = [("pzw", 1, kind) for kind in ("raw", "shielded")]
        configs += [("batched", b, kind) for kind in ("raw", "shielded") for b in batches]
        configs += [(v, TARGET_B, "shielded") for v in args.variants]
        vmas = [("vmas", b, "raw") for b in batches] if use_vmas else []
        info = {}
        for cfg in configs + vmas:
            path, b, kind = cfg
            for t in targets if path != "vmas" else [cur]:
                info[t.label, cfg] = t.call(
                    "prepare", key=f"{path}{b}{kind}",
                    path="batched" if path in VARIANTS else path, b=b,
                    shield="mlccst" if kind == "shielded" else None, n=n,
                    episode=args.episode, seed=args.seed, warmup=args.warmup,
                    **({} if path == "vmas" else {"info_level": args.info_level}),
                    **({"variant": path} if path in VARIANTS else {}))
            print(f"built {_name(path)} B = {b} {kind}: " + ", ".join(
                f"{t.label} {info[t.label, cfg]['build_s']:.2f} s + first step "
                f"{info[t.label, cfg]['first_step_s']:.2f} s"
                for t in (targets if path != "vmas" else [cur])), file=sys.stderr, flush=True)
        rates: dict = {}
        for r in range(args.rounds):
            order = configs + vmas
            if r % 2:
                order = order[::-1]
            for cfg in order:
                path, b, kind = cfg
                for t in T.order_for_round(targets, r) if path != "vmas" else [cur]:
                    out = t.call("run", key=f"{path}{b}{kind}", seconds=args.seconds)
                    rates.setdefault((t.label, cfg), []).append(out["steps"] / out["seconds"])
            print(f"round {r + 1}/{args.rounds} done, load average {T.load_average()}",
                  file=sys.stderr, flush=True)
        slow = {(t.label, cfg): t.call("slow_calls", key=f"{cfg[0]}{cfg[1]}{cfg[2]}")
                for cfg in configs if cfg[0] != "pzw" and cfg[2] == "shielded"
                for t in targets}
        print(f"load average at the end: {T.load_average()}")

    def x_vmas(label, cfg):
        v = rates.get((cur.label, ("vmas", cfg[1], "raw")))
        return _per_round(rates[label, cfg], v) if v else None

    def x_pzw(label, cfg):
        return _per_round(rates[label, cfg], rates[label, ("pzw", 1, cfg[2])])

    def x_one_map(label, cfg):
        return _per_round(rates[label, cfg], rates[label, ("batched", TARGET_B, "shielded")])

    for t in targets:
        rows = []
        for cfg in configs + (vmas if t is cur else []):
            path, b, kind = cfg
            rr = rates[t.label, cfg]
            s = slow.get((t.label, cfg))
            if path not in ("pzw", "vmas") and kind == "shielded":
                compiled = "yes" if info[t.label, cfg]["batch_shield"] else "no (per-copy loop)"
                if s is not None:
                    compiled += f", {sum(s.values())} copy-steps to Python" + (
                        f" ({', '.join(f'{k} {v}' for k, v in sorted(s.items()))})" if s else "")
            else:
                compiled = "-"
            rows.append([_name(path), str(b), kind, f"{T.median(rr):,.0f}",
                         f"{min(rr):,.0f}-{max(rr):,.0f}",
                         T.fmt(x_pzw(t.label, cfg), 1, "x") if path != "vmas" else "-",
                         T.fmt(x_one_map(t.label, cfg), 2, "x")
                         if path in VARIANTS and TARGET_B in batches else "-",
                         T.fmt(x_vmas(t.label, cfg), 2, "x") if path != "vmas" else "1.00x",
                         compiled])
        T.print_table(["path", "B", "shield", "env steps/s (median)", "min-max",
                       "x PettingZooWrapper (same shield)",
                       "x single integrator, one map (B = 64)", "x VMAS (same B)",
                       "filter of all copies in one compiled call"], rows,
                      title=f"### {t.label}" + (f" ({t.ref})" if t.ref else "") +
                            f": env steps/s through TorchRL, N = {n}")
    if len(targets) > 1:
        rows = []
        for cfg in configs:
            path, b, kind = cfg
            bb, cc = rates["baseline", cfg], rates["current", cfg]
            rows.append([_name(path), str(b), kind, f"{T.median(bb):,.0f}",
                         f"{T.median(cc):,.0f}", T.fmt(_per_round(cc, bb), 2, "x"),
                         T.fmt(x_vmas("baseline", cfg), 2, "x"),
                         T.fmt(x_vmas("current", cfg), 2, "x")])
        T.print_table(["path", "B", "shield", "before steps/s", "after steps/s",
                       "speed-up (median of per-round ratios)", "before x VMAS",
                       "after x VMAS"], rows, title="### Before / after (same run)")

    rows = []
    if TARGET_B in batches:
        for (kind, ref), limit in TARGETS.items():
            cfg = ("batched", TARGET_B, kind)
            val = x_vmas(cur.label, cfg) if ref == "vmas" else x_pzw(cur.label, cfg)
            what = "VMAS `navigation` B = 64" if ref == "vmas" else \
                "the PettingZooWrapper (same shield)"
            rows.append([f"B = 64 {kind}, x {what}", T.fmt(val, 2, "x"), f">= {limit:g}x",
                         T.met(val, limit, at_most=False) if val is not None else "-"])
        for v in args.variants:
            if VARIANTS[v][1] is None:
                continue
            val = x_one_map(cur.label, (v, TARGET_B, "shielded"))
            rows.append([f"B = 64 shielded, {v}, x single integrator on one map",
                         T.fmt(val, 2, "x"), f">= {VARIANTS[v][1]:g}x",
                         T.met(val, VARIANTS[v][1], at_most=False)])
    big = max(batches)
    if TARGET_B in batches and big > TARGET_B:
        for kind in ("raw", "shielded"):
            val = _per_round(rates[cur.label, ("batched", big, kind)],
                             rates[cur.label, ("batched", TARGET_B, kind)])
            rows.append([f"{kind}: copy-steps/s at B = {big:,} / at B = 64", T.fmt(val, 2, "x"),
                         ">= 1x", T.met(val, 1.0, at_most=False)])
    if rows:
        T.print_table(["target (current tree)", "measured", "target", "met"], rows,
                      title="### Targets (issues 26 and 33)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
