"""The ``mlccst`` command line (also ``python -m mlccst_env``; ``train.py`` is ``mlccst train``):

- ``rollout``, ``compare``, ``scale`` - the paper's experiments, ``maps`` - a gallery of
  generated maps (:mod:`.experiments`);
- ``train``, ``eval`` - PPO with the shield in the loop, and its evaluation (:mod:`.training`).

A thin layer over :mod:`mlccst_env.experiments` and :mod:`mlccst_env.training`; every option is
in ``docs/cli.md``. Exit status, the same for every subcommand (and ``train.py``):

====  ===================================================================================
0     success
1     invalid value or failed run (a one-line ``mlccst <command>: error: ...`` on stderr)
2     bad command line (unknown option, missing argument; argparse's one-line message)
128+s stopped by signal s after the cleanup of ``docs/cli.md``: 130 Ctrl-C (SIGINT), 143
      SIGTERM, 129 SIGHUP (finished sweep rows are kept, workers terminated)
====  ===================================================================================
"""

from __future__ import annotations

import argparse
import sys

from .._version import __version__
from ..errors import MLCCSTError, interrupt_of
from . import experiments, training

__all__ = ["EXIT_ERROR", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130  # 128 + SIGINT


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (no usage dump) and exit status 2."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="mlccst", description="MLCCST multi-robot LOS connectivity: the "
                    "paper's experiments (Fig. 1, 3, 4) and RL training with the shield.")
    parser.add_argument("--version", action="version", version=f"mlccst_env {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=Parser)
    experiments.add_commands(sub)
    training.add_commands(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``mlccst`` console script; returns the exit status."""
    from ..experiments.workers import handle_signals

    args = build_parser().parse_args(argv)
    name = args.command
    try:
        with handle_signals():  # SIGINT / SIGTERM / SIGHUP -> Interrupted, cleanup, exit
            return args.handler(args)
    except MLCCSTError as exc:
        print(f"mlccst {name}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:  # the OS's words and the file, without "[Errno N]"
        where = f" {exc.filename}" if exc.filename else ""
        print(f"mlccst {name}: error: cannot use{where}: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt as exc:
        return _interrupted(name, exc)
    except Exception as exc:
        interrupt = interrupt_of(exc)  # a signal that surfaced through C code
        if interrupt is None:
            raise
        return _interrupted(name, interrupt)


def _interrupted(name: str, exc: KeyboardInterrupt) -> int:
    signum = getattr(exc, "signum", 2)
    print(f"mlccst {name}: {str(exc) or 'interrupted'}", file=sys.stderr)
    return 128 + signum


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
