"""Command line of ``python train.py`` (train, or ``--eval MODEL`` to evaluate)."""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import MLCCSTError
from ..shield.params import METHODS
from .config import LEARN_FROM, TrainConfig

__all__ = ["build_parser", "main"]

_DEFAULT = TrainConfig()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="train.py",
        description="PPO with one policy shared by all robots and the MLCCST shield in the "
                    "loop (docs/training.md). With --eval MODEL: roll the trained policy and "
                    "the scripted policy out on the same seeds and compare.")
    p.add_argument("--eval", metavar="MODEL", default=None,
                   help="evaluate a trained model (final_model.zip, a checkpoint, or the run "
                        "directory) instead of training")
    env = p.add_argument_group("environment")
    env.add_argument("--scenario", default=_DEFAULT.scenario,
                     help="built-in scenario name or TOML file (default %(default)s)")
    env.add_argument("--num-robots", type=int, default=_DEFAULT.num_robots,
                     help="team size N (default %(default)s)")
    env.add_argument("--dynamics", default=_DEFAULT.dynamics,
                     choices=("single_integrator", "unicycle"))
    env.add_argument("--max-steps", type=int, default=_DEFAULT.max_steps,
                     help="episode length in control steps (default %(default)s)")
    env.add_argument("--shield", default=None, choices=METHODS,
                     help=f"filter in the loop (default {_DEFAULT.shield}; with --eval: the "
                          "training one)")
    env.add_argument("--learn-from", default=_DEFAULT.learn_from, choices=LEARN_FROM,
                     help="action stored for the policy gradient: the sampled (nominal) one or "
                          "the shield's applied one (default %(default)s; docs/training.md)")
    env.add_argument("--correction-penalty", type=float, default=_DEFAULT.correction_penalty,
                     help="reward weight c of -c |u_i - u_hat_i|^2 / u_max^2 (default 0)")
    env.add_argument("--disconnect-penalty", type=float, default=_DEFAULT.disconnect_penalty)
    run = p.add_argument_group("training")
    run.add_argument("--timesteps", type=int, default=_DEFAULT.timesteps,
                     help="total robot-steps (default %(default)s)")
    run.add_argument("--seed", type=int, default=_DEFAULT.seed)
    run.add_argument("--n-envs", type=int, default=_DEFAULT.n_envs,
                     help="env copies, each contributing N slots (default %(default)s)")
    run.add_argument("--num-cpus", type=int, default=_DEFAULT.num_cpus,
                     help="worker processes for the copies; 0/1 = in-process (default)")
    run.add_argument("--torch-threads", type=int, default=_DEFAULT.torch_threads)
    run.add_argument("--checkpoint-freq", type=int, default=_DEFAULT.checkpoint_freq,
                     help="timesteps between checkpoints, 0 = none (default %(default)s)")
    run.add_argument("--n-steps", type=int, default=_DEFAULT.n_steps,
                     help="PPO steps per slot and rollout (default %(default)s)")
    run.add_argument("--batch-size", type=int, default=_DEFAULT.batch_size)
    run.add_argument("--n-epochs", type=int, default=_DEFAULT.n_epochs)
    run.add_argument("--learning-rate", type=float, default=_DEFAULT.learning_rate)
    run.add_argument("--ent-coef", type=float, default=_DEFAULT.ent_coef)
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--out", default=None,
                     help="output directory (default runs/ppo_<shield>; with --eval: "
                          "<run dir>/eval)")
    ev = p.add_argument_group("evaluation (--eval)")
    ev.add_argument("--eval-seeds", default="100,101,102",
                    help="comma-separated start-state seeds (default %(default)s)")
    ev.add_argument("--eval-steps", type=int, default=None,
                    help="episode length (default: the training --max-steps)")
    ev.add_argument("--no-animation", action="store_true", help="skip the GIFs")
    return p


def _config(args) -> TrainConfig:
    return TrainConfig(
        scenario=args.scenario, num_robots=args.num_robots, dynamics=args.dynamics,
        max_steps=args.max_steps, shield=args.shield or _DEFAULT.shield,
        learn_from=args.learn_from, correction_penalty=args.correction_penalty,
        disconnect_penalty=args.disconnect_penalty, timesteps=args.timesteps, seed=args.seed,
        n_envs=args.n_envs, num_cpus=args.num_cpus, torch_threads=args.torch_threads,
        checkpoint_freq=args.checkpoint_freq, n_steps=args.n_steps, batch_size=args.batch_size,
        n_epochs=args.n_epochs, learning_rate=args.learning_rate, ent_coef=args.ent_coef,
        progress=not args.no_progress)


def _run_eval(args) -> int:
    from pathlib import Path

    from .evaluate import evaluate, format_table
    from .ppo import _run_dir

    try:
        seeds = tuple(int(s) for s in args.eval_seeds.split(",") if s.strip())
    except ValueError:
        raise MLCCSTError(f"--eval-seeds expects integers like 100,101,102, got "
                          f"{args.eval_seeds!r}") from None
    model = Path(args.eval)
    run_dir = model if model.is_dir() else _run_dir(model)
    out = Path(args.out) if args.out else run_dir / "eval"
    res = evaluate(model, seeds=seeds, steps=args.eval_steps, shield=args.shield,
                   out_dir=out, animation=not args.no_animation,
                   progress=not args.no_progress)
    print(f"{res['model']}: shield={res['method']}, seeds {res['seeds']}, "
          f"{res['rollout_config']['steps']} steps, mean over seeds")
    print(format_table(res))
    print(f"written to {out}")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.eval:
            return _run_eval(args)
        from .ppo import train

        config = _config(args)
        out = args.out or f"runs/ppo_{config.shield}"
        res = train(config, out_dir=out)
        s = res.summary
        print(json.dumps({"out": out, "timesteps": s["timesteps"],
                          "wall_time_s": round(s["wall_time_s"], 1),
                          "timesteps_per_s": round(s["timesteps_per_s"], 1),
                          "episodes": len(s["episodes"]), "shield": s["shield"]}, indent=1))
        return 0
    except MLCCSTError as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
