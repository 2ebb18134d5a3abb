"""``mlccst rollout | compare | scale``: the paper's experiments, and ``mlccst maps``: a gallery of
generated maps (see ``docs/cli.md``)."""

from __future__ import annotations

import argparse
import sys

from ..experiments.config import SCRIPTED_POLICIES
from ..shield.params import METHODS
from ..world.dynamics import DYNAMICS

__all__ = ["add_commands"]


def _common(p: argparse.ArgumentParser, steps: int = 1500) -> None:
    p.add_argument("--scenario", default="paper",
                   help="built-in scenario name (paper, scale), a scenario .toml file, "
                        "'random:SEED' (a generated map) or 'random' (the map of --seed; a "
                        "new map per trial in scale)")
    p.add_argument("--dynamics", default="single_integrator", choices=DYNAMICS)
    p.add_argument("--steps", type=int, default=steps, help="control steps per episode")
    p.add_argument("--solver", default=None,
                   help="QP solver: 'auto' (default: ShieldParams.solver), 'compiled' (the "
                        "package's own for the working-set QPs, daqp as its fallback) or any "
                        "installed qpsolvers name")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="world-limit or shield-parameter override, repeatable "
                        "(e.g. --param r_comm=0.6 --param gamma=5)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out (it is kept until the new one is "
                   "complete); without it such an --out is refused")


def _media(p: argparse.ArgumentParser) -> None:
    p.add_argument("--num-robots", type=int, default=None,
                   help="team size N (default: the scenario's, 40 for paper)")
    p.add_argument("--seed", type=int, default=0, help="start-state seed (integer >= 0)")
    p.add_argument("--save-trajectory", action="store_true", help="write trajectory.npz")
    p.add_argument("--snapshots", default="", metavar="T1,T2,...",
                   help="steps to save as PNG snapshots, e.g. 1,700,1500")
    p.add_argument("--frame-stride", type=int, default=10,
                   help="render every k-th step into rollout.gif (default 10)")
    p.add_argument("--frame-width", type=int, default=640, help="frame width in pixels")
    p.add_argument("--fps", type=int, default=15, help="animation frame rate")
    p.add_argument("--no-animation", action="store_true", help="skip rollout.gif / .mp4")
    p.add_argument("--policy", default="scripted", choices=SCRIPTED_POLICIES,
                   help="the nominal controller: 'scripted' (the plain task policy, the "
                        "paper's) or 'escape' (the same with an escape from the shield's "
                        "deadlocks, mlccst_env.agents.EscapePolicy)")


def add_commands(sub) -> None:
    """Add ``rollout``, ``compare`` and ``scale`` to the subparsers ``sub``."""
    p = sub.add_parser("rollout", help="one episode: metrics.csv, summary.json, GIF, snapshots",
                       description="Run one shielded episode of a scripted task policy "
                                   "(--policy).")
    _common(p)
    _media(p)
    p.add_argument("--method", default="mlccst", choices=METHODS)
    p.add_argument("--out", default="runs/rollout", help="output directory")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="rerun the 'config' of a summary.json (other run options ignored)")
    p.set_defaults(handler=_rollout)

    p = sub.add_parser("compare", help="several methods on one scenario and seed (Fig. 3)",
                       description="Same scenario and seed under several methods.")
    _common(p)
    _media(p)
    p.add_argument("--methods", nargs="+", default=["mlccst", "fixed", "mccst"],
                   choices=METHODS, metavar="METHOD",
                   help=f"methods to compare (from {', '.join(METHODS)})")
    p.add_argument("--out", default="runs/compare", help="output directory")
    p.set_defaults(handler=_compare)

    p = sub.add_parser("scale", help="team sizes x trials x methods, parallel (Fig. 4)",
                       description="Sweep team sizes x trials (seeds 0..T-1) x methods in "
                       "worker processes or on a Ray cluster; rerun with the same --out to "
                       "resume.")
    _common(p)
    p.add_argument("--sizes", nargs="+", type=int, default=[16, 24, 32, 40, 48, 56, 64])
    p.add_argument("--trials", type=int, default=10, help="trials per size (seeds 0..T-1)")
    p.add_argument("--methods", nargs="+", default=["mlccst", "fixed", "mccst"],
                   choices=METHODS, metavar="METHOD")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: all cores); with --backend ray the local "
                   "runtime's CPUs, or with --address the most trials in flight")
    p.add_argument("--backend", default="process", choices=("process", "serial", "ray"),
                   help="process pool (default), in-process serial, or Ray tasks "
                   "(pip install 'mlccst_env[ray]'; see docs/cluster.md)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="with --backend ray: join the Ray cluster at ADDR (HEAD:6379 or auto) "
                   "instead of starting a local runtime")
    p.add_argument("--retry-failed", action="store_true",
                   help="rerun trials recorded as failed instead of skipping them")
    p.add_argument("--out", default="runs/scale", help="output directory")
    p.set_defaults(handler=_scale)

    _add_maps(sub)


def _add_maps(sub) -> None:
    p = sub.add_parser("maps", help="a gallery of generated maps (PNG), and their TOML files",
                       description="Draw the generated maps random:SEED of the given seeds "
                       "into OUT/maps.png (starts, task sites, task configuration) with "
                       "OUT/maps.json; --export also writes each as OUT/random_SEED.toml, a "
                       "scenario file the loader reads back identically. OUT is a run "
                       "directory like rollout's: refused when used unless --overwrite, "
                       "written all or nothing, its files listed in OUT/run.json.")
    p.add_argument("--seeds", default="0:12", metavar="SEEDS",
                   help="map seeds: LO:HI (HI excluded), LO-HI (HI included), one seed, or a "
                        "comma list of those; 0:3 and 0-2 are both 0, 1, 2 "
                        "(default %(default)s)")
    p.add_argument("--num-robots", type=int, default=40, help="team size N (default 40)")
    p.add_argument("--num-subgroups", type=int, default=4, help="subgroups M (default 4)")
    p.add_argument("--obstacles", type=int, nargs="+", default=None, metavar="N",
                   help="obstacle count N (0 ... 64), or a range LO HI; a door wall counts "
                        "as one (default: about one per 2 m^2 to one per m^2)")
    p.add_argument("--size", type=float, nargs=2, default=(3.2, 2.0), metavar=("W", "H"),
                   help="workspace width and height in m (default 3.2 2.0)")
    p.add_argument("--behaviors", default=None, metavar="B",
                   help="'random' (drawn per map) or comma-separated names, one per subgroup "
                        "(default: subgroup 0 rendezvous, the others circle)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="world-limit override, repeatable (e.g. --param r_comm=0.6)")
    p.add_argument("--columns", type=int, default=4, help="maps per row, >= 1 (default 4)")
    p.add_argument("--export", action="store_true", help="write OUT/random_SEED.toml too")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", default="runs/maps", help="output directory")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the gallery (or other run) already in --out: the new one is "
                        "swapped in complete, nothing of the old stays; without it such an "
                        "--out is refused")
    p.set_defaults(handler=_maps)


def _maps(args) -> int:
    from ..errors import ConfigError
    from ..experiments import parse_param
    from ..experiments.maps import run_maps
    from ..experiments.seeds import parse_seeds
    from ..scenarios import MapGenerator
    from ..world import WorldLimits

    params = dict(parse_param(t) for t in args.param)
    try:
        limits = WorldLimits.from_dict(params)
    except ConfigError as exc:
        raise ConfigError(f"--param: {exc} (maps take world limits only)") from None
    if args.obstacles is not None and len(args.obstacles) > 2:
        raise ConfigError(f"--obstacles takes a count or LO HI, got {args.obstacles}")
    behaviors = args.behaviors
    if behaviors is not None and behaviors != "random":
        behaviors = [b.strip() for b in behaviors.split(",")]
    obstacles = args.obstacles
    if obstacles is not None:  # one count, or a (lo, hi) range
        obstacles = obstacles[0] if len(obstacles) == 1 else tuple(obstacles)
    gen = MapGenerator(num_robots=args.num_robots, num_subgroups=args.num_subgroups,
                       behaviors=behaviors, size=tuple(args.size), limits=limits,
                       obstacles=obstacles)
    res = run_maps(list(parse_seeds(args.seeds)), args.out, gen, export=args.export,
                   columns=args.columns, progress=not args.quiet, overwrite=args.overwrite)
    redrawn = sum(m["draws"] - 1 for m in res["maps"])
    print(f"{len(res['maps'])} maps ({redrawn} obstacle layouts redrawn); wrote "
          f"{', '.join(sorted(p.name for p in res['paths'].values()))}"
          f"{' and one random_SEED.toml per map' if args.export else ''} to {args.out}")
    return 0


def _params(args) -> dict:
    from ..experiments import parse_param

    params = dict(parse_param(t) for t in args.param)
    if args.solver is not None:
        params["solver"] = args.solver
    return params


def _config(args, method: str):
    from ..experiments import RolloutConfig, parse_snapshots

    return RolloutConfig(
        scenario=args.scenario, num_robots=args.num_robots, method=method,
        dynamics=args.dynamics, steps=args.steps, seed=args.seed, params=_params(args),
        save_trajectory=args.save_trajectory, animation=not args.no_animation,
        frame_stride=args.frame_stride, frame_width=args.frame_width, fps=args.fps,
        snapshots=parse_snapshots(args.snapshots), policy=args.policy,
    )


def _check_scenario(config) -> None:
    """Load the scenario once so a bad file or N fails before any work starts."""
    from ..scenarios import scenario_source

    limit_overrides, _ = config.split_params()
    scenario_source(config.scenario, config.num_robots, **limit_overrides)


def _note(args, skipped) -> None:
    """One stderr line per missing extra whose outputs were skipped."""
    from ..experiments.media import skipped_lines

    for line in skipped_lines(skipped):
        print(f"mlccst {args.command}: {line}", file=sys.stderr)


def _rollout(args) -> int:
    from ..experiments import RolloutConfig, run_rollout

    config = RolloutConfig.from_file(args.config) if args.config else _config(args, args.method)
    _check_scenario(config)
    res = run_rollout(config, out_dir=args.out, progress=not args.quiet,
                      overwrite=args.overwrite)
    _note(args, res.skipped)
    agg = res.summary["aggregates"]
    print(f"{config.method}, {config.policy}: N={res.summary['num_robots']} steps={agg['steps']} "
          f"filter {agg['mean_filter_ms']:.2f} ms/step, min D robots "
          f"{agg['min_robot_distance']:.4f} m, min D obstacles {agg['min_obstacle_distance']:.4f}"
          f" m, final D_ave {agg['final_task_distance']:.4f} m, LOS-disconnected steps "
          f"{agg['disconnected_steps']}, collision steps {agg['collision_steps']}, fallbacks "
          f"{agg['fallbacks']}")
    print(f"wrote {', '.join(sorted(p.name for p in res.paths.values()))} to {args.out}")
    return 0


def _compare(args) -> int:
    from ..experiments import run_compare

    config = _config(args, args.methods[0])
    _check_scenario(config)
    res = run_compare(config, args.methods, out_dir=args.out, progress=not args.quiet,
                      overwrite=args.overwrite)
    _note(args, res.skipped)
    print(res.markdown, end="")
    print(f"wrote {', '.join(sorted(p.name for p in res.paths.values()))} and one directory "
          f"per method to {args.out}")
    return 0


def _scale(args) -> int:
    from ..experiments import run_scale

    res = run_scale(args.sizes, args.trials, args.methods, args.scenario, args.steps,
                    args.dynamics, _params(args), out_dir=args.out, workers=args.workers,
                    backend=args.backend, retry_failed=args.retry_failed,
                    progress=not args.quiet, address=args.address, overwrite=args.overwrite)
    _note(args, res.omitted)
    if res.replaced:
        print(f"mlccst scale: the sweep in {args.out} had other settings and no ok trial; "
              f"replaced it (run {res.replaced} -> {res.run_id})", file=sys.stderr)
    if res.ignored:
        print(f"mlccst scale: {res.ignored} line(s) of {args.out}/scale.csv do not count "
              f"(cut by a kill, damaged, of another run, or a trial logged again)", file=sys.stderr)
    print(res.markdown, end="")
    failed = sum(r["status"] != "ok" for r in res.rows)
    print(f"{res.ran} trials run, {res.skipped} already in {args.out}/scale.csv, "
          f"{failed} failed (see the error column)")
    if res.rows and failed == len(res.rows):
        first = next(r["error"] for r in res.rows if r["status"] != "ok")
        print(f"mlccst scale: error: every trial failed (first: {first})", file=sys.stderr)
        return 1
    if res.not_run:
        lost = "the Ray runtime went away" if args.backend == "ray" else "a worker process died"
        print(f"mlccst scale: error: {lost}; {res.not_run} trials did not run, "
              f"rerun the same command to resume", file=sys.stderr)
        return 1
    return 0
