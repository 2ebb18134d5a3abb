"""``mlccst train`` and ``mlccst eval``: PPO with the shield in the loop (``docs/training.md``).

``python train.py ARGS`` is ``mlccst train ARGS``, and ``python train.py --eval MODEL ARGS``
is ``mlccst eval MODEL ARGS`` (:func:`train_py_main`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..envs.los_coordination import ACTION_MODES, NOMINALS
from ..errors import ConfigError, interrupt_of
from ..experiments.seeds import SEEDS_SYNTAX
from ..shield.params import METHODS
from ..training.config import (
    BACKENDS,
    CRITICS,
    ENV_VERSIONS,
    LEARN_FROM,
    RLLIB_POLICIES,
    TEAM_SCOPES,
    TrainConfig,
)
from ..training.seeds import SELECTION_SEEDS, TEST_SEEDS
from ..world.dynamics import DYNAMICS

__all__ = ["NAMED_SEEDS", "add_commands", "parse_seeds", "train_py_main"]

_DEFAULT = TrainConfig()
#: TrainConfig fields set one to one from an option of the same name
_FIELDS = ("scenario", "num_robots", "dynamics", "shield", "learn_from", "correction_penalty",
           "intervention_penalty", "held_edges", "penalty_ramp", "observe_correction",
           "disconnect_penalty", "env_version", "residual", "neighbours", "own_neighbours",
           "other_neighbours", "team_reward", "team_reward_scope", "cost_limit", "timesteps",
           "seed", "n_envs", "num_cpus", "torch_threads", "checkpoint_freq", "n_steps",
           "batch_size", "n_epochs", "learning_rate", "ent_coef", "gamma", "log_std_init",
           "backend", "critic", "gae_lambda", "clip_range", "vf_coef", "max_grad_norm",
           "nominal", "action_mode", "subgoal_range", "region_reward", "success_reward",
           "progress_reward", "hold_in_region", "hold_fade", "hold_escape",
           "escape_trigger", "trigger_init", "trigger_log_std_init", "map_workers",
           "time_left", "in_region", "progress_clock")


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
    env.add_argument("--mixed-sizes", type=int, nargs="+", default=None, metavar="N",
                     help="team sizes of the env copies, cycled (e.g. 8 16 with --n-envs 2)")
    env.add_argument("--dynamics", default=_DEFAULT.dynamics, choices=DYNAMICS)
    env.add_argument("--env-version", type=int, default=_DEFAULT.env_version,
                     choices=ENV_VERSIONS, help="los_coordination version (default 2)")
    env.add_argument("--max-cycles", type=int, default=None,
                     help=f"episode length in control steps (default {_DEFAULT.max_cycles})")
    # the 0.1 name, kept working (with a note on stderr) but no longer listed
    env.add_argument("--max-steps", dest="max_steps", type=int, default=None,
                     help=argparse.SUPPRESS)
    env.add_argument("--episode-lengths", type=int, nargs=2, default=None, metavar=("LO", "HI"),
                     help="draw each training episode's length from [LO, HI]")
    env.add_argument("--shield", default=_DEFAULT.shield, choices=METHODS,
                     help="filter in the loop (default %(default)s)")
    env.add_argument("--residual", action="store_true",
                     help="learn a residual on top of the scripted policy's command")
    env.add_argument("--nominal", default=_DEFAULT.nominal, choices=NOMINALS,
                     help="the controller a residual adds to and sub-goals move: 'task' (the "
                          "plain scripted policy, default) or 'escape' (its deadlock escape)")
    env.add_argument("--action-mode", default=_DEFAULT.action_mode, choices=ACTION_MODES,
                     help="'command' (the action is the velocity, default) or 'subgoal' (the "
                          "action moves the nominal controller's target and waypoint)")
    env.add_argument("--subgoal-range", type=float, default=_DEFAULT.subgoal_range,
                     metavar="M", help="largest sub-goal offset in m (default %(default)s)")
    env.add_argument("--observe-time-left", dest="time_left", action="store_true",
                     help="observe the share of the episode still to run")
    env.add_argument("--observe-in-region", dest="in_region", action="store_true",
                     help="observe the own in-region flag and the team's share in its regions")
    env.add_argument("--observe-progress", dest="progress_clock", action="store_true",
                     help="observe the steps since the team last made progress and the "
                          "nominal controller's escape flag")
    env.add_argument("--region-reward", type=float, default=_DEFAULT.region_reward,
                     help="reward per robot and step within 1 cm of its task region")
    env.add_argument("--success-reward", type=float, default=_DEFAULT.success_reward,
                     help="reward to every robot on each step the whole team is in its "
                          "regions (team success)")
    env.add_argument("--hold-in-region", action="store_true",
                     help="a robot within its task region is commanded by the nominal "
                          "controller, whatever the policy's action")
    env.add_argument("--hold-fade", type=float, default=_DEFAULT.hold_fade, metavar="M",
                     help="with --hold-in-region: the correction fades to zero over the last "
                          "M metres before the region")
    env.add_argument("--hold-escape", action="store_true",
                     help="with --nominal escape: every robot takes the escape controller's "
                          "command while it escapes a stall, whatever the policy's action")
    env.add_argument("--escape-trigger", action="store_true",
                     help="with --nominal escape: a third action entry per robot, its vote to "
                          "start the escape now (after a 20-step stall, not the 60 the "
                          "controller waits for)")
    env.add_argument("--trigger-init", type=float, default=_DEFAULT.trigger_init,
                     metavar="B", help="with --escape-trigger: the vote's initial mean (0: a "
                     "coin flip per stalled step; -0.5: escape's own timing)")
    env.add_argument("--trigger-log-std-init", type=float,
                     default=_DEFAULT.trigger_log_std_init, metavar="L",
                     help="with --escape-trigger: the vote's initial log std (default: "
                          "--log-std-init)")
    env.add_argument("--progress-reward", type=float, default=_DEFAULT.progress_reward,
                     help="weight of the progress term (default 1; 0: only the arrival "
                          "terms and penalties are paid)")
    env.add_argument("--learn-from", default=_DEFAULT.learn_from, choices=LEARN_FROM,
                     help="action stored for the policy gradient: the sampled (nominal) one or "
                          "the shield's applied one (default %(default)s; docs/training.md)")
    env.add_argument("--team-reward", type=float, default=_DEFAULT.team_reward, metavar="W",
                     help="weight of the subgroup's / team's mean progress in the reward")
    env.add_argument("--team-reward-scope", default=_DEFAULT.team_reward_scope,
                     choices=TEAM_SCOPES)
    env.add_argument("--correction-penalty", type=float, default=_DEFAULT.correction_penalty,
                     help="reward weight c of -c |u_i - u_hat_i|^2 / u_max^2 (default 0)")
    env.add_argument("--intervention-penalty", type=float,
                     default=_DEFAULT.intervention_penalty,
                     help="reward -b on each step the shield corrected the robot (default 0)")
    env.add_argument("--cost-limit", type=float, default=None, metavar="FRACTION",
                     help="hold the corrected fraction of robot-steps at FRACTION with a PID "
                          "Lagrange multiplier (instead of --intervention-penalty)")
    env.add_argument("--lagrangian-gains", type=float, nargs=3, default=None,
                     metavar=("KP", "KI", "KD"),
                     help=f"gains of the multiplier (default {list(_DEFAULT.lagrangian_gains)})")
    env.add_argument("--disconnect-penalty", type=float, default=_DEFAULT.disconnect_penalty)
    env.add_argument("--observe-correction", action="store_true",
                     help="observe the shield's last change of the robot's own command")
    env.add_argument("--penalty-ramp", type=float, default=_DEFAULT.penalty_ramp,
                     metavar="FRACTION",
                     help="grow both penalties from 0 over this fraction of the timesteps "
                          "(default 0: full weight from the start)")
    env.add_argument("--held-edges", type=int, default=_DEFAULT.held_edges, metavar="H",
                     help="observe the robot's H tightest held tree edges (dx, dy, range "
                          "margin, valid); default 0 (the 52-d observation)")
    env.add_argument("--neighbours", type=int, default=_DEFAULT.neighbours, metavar="K",
                     help="observe the K nearest robots (default %(default)s)")
    env.add_argument("--own-neighbours", type=int, default=_DEFAULT.own_neighbours,
                     metavar="K", help="observe the K nearest robots of the own subgroup")
    env.add_argument("--other-neighbours", type=int, default=_DEFAULT.other_neighbours,
                     metavar="K", help="observe the K nearest robots of the other subgroups")
    run = p.add_argument_group("training")
    run.add_argument("--timesteps", type=int, default=_DEFAULT.timesteps,
                     help="total robot-steps (default %(default)s)")
    run.add_argument("--seed", type=int, default=_DEFAULT.seed)
    run.add_argument("--n-envs", type=int, default=_DEFAULT.n_envs,
                     help="env copies, each contributing N slots (default %(default)s)")
    run.add_argument("--num-cpus", type=int, default=_DEFAULT.num_cpus,
                     help="worker processes for the copies; 0/1 = in-process (default)")
    run.add_argument("--map-workers", type=int, default=_DEFAULT.map_workers, metavar="W",
                     help="with --scenario random (backend torchrl): W worker processes make "
                          "the copies' next generated maps while they step (default 0)")
    run.add_argument("--torch-threads", type=int, default=_DEFAULT.torch_threads)
    run.add_argument("--checkpoint-freq", type=int, default=_DEFAULT.checkpoint_freq,
                     help="timesteps between checkpoints, 0 = none (default %(default)s)")
    run.add_argument("--n-steps", type=int, default=_DEFAULT.n_steps,
                     help="PPO steps per slot and rollout (default %(default)s)")
    run.add_argument("--batch-size", type=int, default=_DEFAULT.batch_size)
    run.add_argument("--n-epochs", type=int, default=_DEFAULT.n_epochs)
    run.add_argument("--learning-rate", type=float, default=_DEFAULT.learning_rate)
    run.add_argument("--ent-coef", type=float, default=_DEFAULT.ent_coef)
    run.add_argument("--gamma", type=float, default=_DEFAULT.gamma,
                     help="discount factor (default %(default)s)")
    run.add_argument("--gae-lambda", type=float, default=_DEFAULT.gae_lambda,
                     help="GAE lambda (default %(default)s)")
    run.add_argument("--clip-range", type=float, default=_DEFAULT.clip_range,
                     help="PPO ratio clip (default %(default)s)")
    run.add_argument("--vf-coef", type=float, default=_DEFAULT.vf_coef,
                     help="value loss coefficient (default %(default)s)")
    run.add_argument("--max-grad-norm", type=float, default=_DEFAULT.max_grad_norm,
                     help="gradient clipping norm (default %(default)s)")
    run.add_argument("--log-std-init", type=float, default=_DEFAULT.log_std_init,
                     help="initial log std of the Gaussian policy (default %(default)s)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    rl = p.add_argument_group("backend")
    rl.add_argument("--backend", default=_DEFAULT.backend, choices=BACKENDS,
                    help="PPO implementation: Stable-Baselines3 (default), RLlib on Ray "
                         "(the rllib extra; docs/cluster.md) or MAPPO / IPPO from TorchRL on "
                         "the batched env (the torchrl extra; docs/training.md)")
    rl.add_argument("--critic", default=_DEFAULT.critic, choices=CRITICS,
                    help="torchrl: a critic centralised on the env's state (mappo, default) "
                         "or on the robot's own observation (ippo)")
    rl.add_argument("--no-value-norm", action="store_true",
                    help="torchrl: no PopArt normalisation of the critic's targets")
    rl.add_argument("--address", default=None, metavar="HEAD:6379",
                    help="rllib: join this Ray cluster (default: a private local runtime)")
    rl.add_argument("--num-env-runners", type=int, default=0, metavar="K",
                    help="rllib: Ray env runners sampling --n-envs copies each (default 0: "
                         "sample in this process)")
    rl.add_argument("--rllib-policies", default="shared", choices=RLLIB_POLICIES,
                    help="rllib: one policy shared by all robots (default) or one per "
                         "subgroup")
    run.add_argument("--out", default=None,
                     help="output directory (default runs/ppo_<shield>)")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the run in --out (and discard an unfinished one there)")
    run.add_argument("--resume", action="store_true",
                     help="continue the unfinished run of --out from its last checkpoint")
    p.set_defaults(handler=_train)

    p = sub.add_parser(
        "eval", help="a trained policy against the scripted ones, behind the shield",
        description="Roll a trained policy and the scripted baselines out on the same seeds and "
                    "compare them paired by seed, with bootstrap confidence intervals (same "
                    "metrics, summary.json and GIF as `mlccst rollout`).")
    p.add_argument("model", metavar="MODEL",
                   help="final_model.zip, a checkpoint, or the run directory written by train")
    p.add_argument("--shield", default=None, choices=METHODS,
                   help="filter in the loop (default: the one it was trained with)")
    p.add_argument("--seeds", "--eval-seeds", dest="seeds", default="test", metavar="SEEDS",
                   help=f"start-state seeds: {SEEDS_SYNTAX} (0:3 and 0-2 are both 0, 1, 2), "
                        f"or 'test' ({TEST_SEEDS[0]}-{TEST_SEEDS[-1]}, the default: nothing "
                        f"was chosen on them) or 'selection' "
                        f"({SELECTION_SEEDS[0]}-{SELECTION_SEEDS[-1]})")
    p.add_argument("--horizons", "--steps", "--eval-steps", dest="horizons", type=int,
                   nargs="+", default=None, metavar="T",
                   help="episode lengths to report (default: the training max_cycles and "
                        "1500)")
    p.add_argument("--num-robots", type=int, default=None,
                   help="team size (default: the training one; the shared policy's "
                        "observation does not depend on N)")
    p.add_argument("--scenario", default=None,
                   help="evaluate on another scenario (default: the training one): a built-in "
                        "name, a TOML file, 'random:S' (one generated map) or 'random' (seed S "
                        "plays the generated map random:S)")
    p.add_argument("--baselines", nargs="+", default=["scripted"], metavar="POLICY",
                   help="scripted controllers to compare with, each paired by seed: "
                        "'scripted' (the plain task policy, the default) and/or 'escape' "
                        "(the task policy with its deadlock escape); the first is the "
                        "summary's 'stats'")
    p.add_argument("--no-animation", action="store_true", help="skip the GIFs")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--out", default=None,
                   help="output directory (default runs/eval/<run name>[-n<N>])")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier evaluation in --out")
    p.set_defaults(handler=_eval)


def _config(args) -> TrainConfig:
    max_cycles = args.max_cycles
    if args.max_steps is not None:
        if max_cycles is not None:
            raise ConfigError("--max-steps is the deprecated name of --max-cycles; give only "
                              "--max-cycles")
        print("mlccst train: --max-steps is deprecated, use --max-cycles", file=sys.stderr)
        max_cycles = args.max_steps
    fields = {name: getattr(args, name) for name in _FIELDS}
    fields["max_cycles"] = _DEFAULT.max_cycles if max_cycles is None else max_cycles
    fields["progress"] = not args.no_progress
    fields["value_norm"] = not args.no_value_norm
    if args.episode_lengths is not None:
        fields["episode_lengths"] = tuple(args.episode_lengths)
    if args.lagrangian_gains is not None:
        fields["lagrangian_gains"] = tuple(args.lagrangian_gains)
    if args.mixed_sizes is not None:
        fields["mixed_sizes"] = tuple(args.mixed_sizes)
    return TrainConfig(**fields)


def _rllib_options(args, config: TrainConfig):
    """The RLlib run's layout (not TrainConfig fields: the same config trains with either
    backend) from ``--address``, ``--num-env-runners``, ``--rllib-policies``; ``None`` for
    the SB3 backend, which refuses them."""
    given = [name for name, on in (("--address", args.address is not None),
                                   ("--num-env-runners", args.num_env_runners != 0),
                                   ("--rllib-policies", args.rllib_policies != "shared"))
             if on]
    if config.backend != "rllib":
        if given:
            raise ConfigError(f"{', '.join(given)} need --backend rllib")
        return None
    from ..training.rllib_backend import RLlibOptions

    return RLlibOptions(policies=args.rllib_policies, num_env_runners=args.num_env_runners,
                        address=args.address)


def _stopped(out) -> None:
    from ..training.checkpoints import latest_checkpoint
    from ..training.rundir import unfinished_runs

    part = unfinished_runs(out)
    if part and latest_checkpoint(part[-1] / "checkpoints") is None:
        print(f"mlccst train: stopped before the run's first checkpoint; `mlccst train "
              f"--resume --out {out}` starts it again from the beginning", file=sys.stderr)
        return
    print(f"mlccst train: stopped; the run's last checkpoint is kept: `mlccst train "
          f"--resume --out {out}` continues it", file=sys.stderr)


def _train(args) -> int:
    from ..training.ppo import train

    config = _config(args)
    rllib = _rllib_options(args, config)
    out = args.out or f"runs/ppo_{config.shield}"
    try:
        res = train(config, out_dir=out, overwrite=args.overwrite, resume=args.resume,
                    rllib=rllib)
    except Exception as exc:  # a signal that surfaced through C code (numba's dispatcher)
        interrupt = interrupt_of(exc)
        if interrupt is None:
            raise
        _stopped(out)
        raise interrupt from None
    except KeyboardInterrupt:
        _stopped(out)
        raise
    s = res.summary
    if args.resume and res.summary["config"] != config.to_dict():
        print("mlccst train: --resume continued the run with its stored configuration",
              file=sys.stderr)
    print(json.dumps({"out": out, "run_id": s["run_id"], "timesteps": s["timesteps"],
                      "wall_time_s": round(s["wall_time_s"], 1),
                      "timesteps_per_s": round(s["timesteps_per_s"] or 0.0, 1),
                      "episodes": len(s["episodes"]), "shield": s["shield"]}, indent=1))
    return 0


#: the seed sets ``mlccst eval --seeds`` takes by name
NAMED_SEEDS = {"test": TEST_SEEDS, "selection": SELECTION_SEEDS}


def parse_seeds(text: str) -> tuple[int, ...]:
    """``mlccst eval --seeds``: the one seed syntax
    (:func:`mlccst_env.experiments.seeds.parse_seeds`) plus the sets of :data:`NAMED_SEEDS`."""
    from ..experiments.seeds import parse_seeds as parse

    return parse(text, named=NAMED_SEEDS)


def _exported_torchrl_checkpoint(model: Path) -> Path:
    """A torchrl checkpoint ``checkpoints/torchrl_<t>_steps.pt`` is evaluated through its
    exported actor, written once beside it as ``checkpoints/export_<t>/`` (what
    :func:`~mlccst_env.training.torchrl_backend.export_checkpoint` makes); anything else
    is returned as given."""
    import re

    m = re.fullmatch(r"torchrl_(\d+)_steps\.pt", model.name)
    if not model.is_file() or m is None:
        return model
    from ..training.policy import EXPORT_SPEC
    from ..training.torchrl_backend import export_checkpoint

    out = model.with_name(f"export_{m.group(1)}")
    if not (out / EXPORT_SPEC).is_file():
        export_checkpoint(model, out)
        print(f"exported the checkpoint's actor to {out}", file=sys.stderr)
    return out


def _eval(args) -> int:
    from ..training.evaluate import evaluate, format_table
    from ..training.policy import run_dir_of

    seeds = parse_seeds(args.seeds)
    model = Path(args.model)
    if not model.exists():
        raise ConfigError(f"MODEL {model} does not exist: pass a run directory written by "
                          f"mlccst train or a model file inside one")
    run_dir = model if model.is_dir() else run_dir_of(model)
    model = _exported_torchrl_checkpoint(model)
    name = run_dir.resolve().name + (f"-n{args.num_robots}" if args.num_robots else "")
    out = Path(args.out) if args.out else Path("runs") / "eval" / name
    res = evaluate(model, seeds=seeds, horizons=args.horizons, shield=args.shield,
                   out_dir=out, animation=not args.no_animation,
                   progress=not args.no_progress, overwrite=args.overwrite,
                   num_robots=args.num_robots, scenario=args.scenario,
                   baselines=tuple(args.baselines))
    print(f"{res['model']}: shield={res['method']}, N = {res['rollout_config']['num_robots']}, "
          f"{len(res['seeds'])} seeds ({res['seeds'][0]}...{res['seeds'][-1]}), paired by seed")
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
