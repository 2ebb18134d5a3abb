"""``mlccst train`` and ``mlccst eval``: PPO with the shield in the loop (``docs/training.md``).

``python train.py ARGS`` is ``mlccst train ARGS``, and ``python train.py --eval MODEL ARGS``
is ``mlccst eval MODEL ARGS`` (:func:`train_py_main`).
"""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import ConfigError
from ..shield.params import METHODS
from ..training.config import LEARN_FROM, TrainConfig
from ..world.dynamics import DYNAMICS

__all__ = ["add_commands", "train_py_main"]

_DEFAULT = TrainConfig()


def add_commands(sub) -> None:
    """Add ``train`` and ``eval`` to the subparsers ``sub``."""
    p = sub.add_parser(
        "train", help="PPO with one shared policy and the shield in the loop",
        description="PPO with one policy shared by all robots and the MLCCST shield in the "
                    "loop (docs/training.md).")
    env = p.add_argument_group("environment")
    env.add_argument("--scenario", default=_DEFAULT.scenario,
                     help="built-in scenario name or TOML file (default %(default)s)")
    env.add_argument("--num-robots", type=int, default=_DEFAULT.num_robots,
                     help="team size N (default %(default)s)")
    env.add_argument("--dynamics", default=_DEFAULT.dynamics, choices=DYNAMICS)
    env.add_argument("--max-cycles", type=int, default=None,
                     help=f"episode length in control steps (default {_DEFAULT.max_cycles})")
    # the 0.1 name, kept working (with a note on stderr) but no longer listed
    env.add_argument("--max-steps", dest="max_steps", type=int, default=None,
                     help=argparse.SUPPRESS)
    env.add_argument("--shield", default=_DEFAULT.shield, choices=METHODS,
                     help="filter in the loop (default %(default)s)")
    env.add_argument("--learn-from", default=_DEFAULT.learn_from, choices=LEARN_FROM,
                     help="action stored for the policy gradient: the sampled (nominal) one or "
                          "the shield's applied one (default %(default)s; docs/training.md)")
    env.add_argument("--correction-penalty", type=float, default=_DEFAULT.correction_penalty,
                     help="reward weight c of -c |u_i - u_hat_i|^2 / u_max^2 (default 0)")
    env.add_argument("--intervention-penalty", type=float,
                     default=_DEFAULT.intervention_penalty,
                     help="reward -b on each step the shield corrected the robot (default 0)")
    env.add_argument("--disconnect-penalty", type=float, default=_DEFAULT.disconnect_penalty)
    env.add_argument("--observe-correction", action="store_true",
                     help="observe the shield's last change of the robot's own command")
    env.add_argument("--penalty-ramp", type=float, default=_DEFAULT.penalty_ramp,
                     metavar="FRACTION",
                     help="grow both penalties from 0 over this fraction of the timesteps "
                          "(default 0: full weight from the start)")
    env.add_argument("--held-edges", type=int, default=_DEFAULT.held_edges, metavar="H",
                     help="observe the robot's H tightest held tree edges (dx, dy, range "
                          "margin); default 0 (the 52-d observation)")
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
                     help="output directory (default runs/ppo_<shield>)")
    p.set_defaults(handler=_train)

    p = sub.add_parser(
        "eval", help="a trained policy against the scripted one, behind the shield",
        description="Roll a trained policy and the scripted policy out on the same seeds and "
                    "compare (same metrics, summary.json and GIF as `mlccst rollout`).")
    p.add_argument("model", metavar="MODEL",
                   help="final_model.zip, a checkpoint, or the run directory written by train")
    p.add_argument("--shield", default=None, choices=METHODS,
                   help="filter in the loop (default: the one it was trained with)")
    p.add_argument("--seeds", "--eval-seeds", dest="seeds", default="100,101,102",
                   help="comma-separated start-state seeds (default %(default)s)")
    p.add_argument("--steps", "--eval-steps", dest="steps", type=int, default=None,
                   help="episode length (default: the training max_cycles)")
    p.add_argument("--num-robots", type=int, default=None,
                   help="team size (default: the training one; the shared policy's "
                        "observation does not depend on N)")
    p.add_argument("--no-animation", action="store_true", help="skip the GIFs")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--out", default=None, help="output directory (default <run dir>/eval)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the rollouts of an earlier evaluation in --out")
    p.set_defaults(handler=_eval)


def _train(args) -> int:
    from ..training.ppo import train

    max_cycles = args.max_cycles
    if args.max_steps is not None:
        if max_cycles is not None:
            raise ConfigError("--max-steps is the deprecated name of --max-cycles; give only "
                              "--max-cycles")
        print("mlccst train: --max-steps is deprecated, use --max-cycles", file=sys.stderr)
        max_cycles = args.max_steps
    config = TrainConfig(
        scenario=args.scenario, num_robots=args.num_robots, dynamics=args.dynamics,
        max_cycles=_DEFAULT.max_cycles if max_cycles is None else max_cycles,
        shield=args.shield, learn_from=args.learn_from,
        correction_penalty=args.correction_penalty,
        intervention_penalty=args.intervention_penalty, held_edges=args.held_edges,
        penalty_ramp=args.penalty_ramp, observe_correction=args.observe_correction,
        disconnect_penalty=args.disconnect_penalty, timesteps=args.timesteps, seed=args.seed,
        n_envs=args.n_envs, num_cpus=args.num_cpus, torch_threads=args.torch_threads,
        checkpoint_freq=args.checkpoint_freq, n_steps=args.n_steps, batch_size=args.batch_size,
        n_epochs=args.n_epochs, learning_rate=args.learning_rate, ent_coef=args.ent_coef,
        progress=not args.no_progress)
    out = args.out or f"runs/ppo_{config.shield}"
    res = train(config, out_dir=out)
    s = res.summary
    print(json.dumps({"out": out, "timesteps": s["timesteps"],
                      "wall_time_s": round(s["wall_time_s"], 1),
                      "timesteps_per_s": round(s["timesteps_per_s"], 1),
                      "episodes": len(s["episodes"]), "shield": s["shield"]}, indent=1))
    return 0


def _eval(args) -> int:
    from pathlib import Path

    from ..training.evaluate import evaluate, format_table
    from ..training.ppo import run_dir_of

    try:
        seeds = tuple(int(s) for s in args.seeds.split(",") if s.strip())
    except ValueError:
        raise ConfigError(f"--seeds expects integers like 100,101,102, got "
                          f"{args.seeds!r}") from None
    model = Path(args.model)
    run_dir = model if model.is_dir() else run_dir_of(model)
    out = Path(args.out) if args.out else run_dir / "eval"
    res = evaluate(model, seeds=seeds, steps=args.steps, shield=args.shield,
                   out_dir=out, animation=not args.no_animation,
                   progress=not args.no_progress, overwrite=args.overwrite,
                   num_robots=args.num_robots)
    print(f"{res['model']}: shield={res['method']}, N = {res['rollout_config']['num_robots']}, "
          f"seeds {res['seeds']}, {res['rollout_config']['steps']} steps, mean over seeds")
    print(format_table(res))
    print(f"written to {out}")
    return 0


def train_py_main(argv: list[str]) -> int:
    """``python train.py ...``: ``mlccst train ...``, or ``mlccst eval MODEL ...`` with
    ``--eval MODEL``."""
    from . import main

    argv = list(argv)
    if "--eval" in argv:
        k = argv.index("--eval")
        if k + 1 >= len(argv):
            return main(["eval"])  # argparse reports the missing MODEL
        model = argv[k + 1]
        return main(["eval", model, *argv[:k], *argv[k + 2:]])
    return main(["train", *argv])
