"""Shared helpers of the benchmark scripts: statistics, Markdown tables, and the baseline.

Not a benchmark itself. ``bench_filter.py``, ``bench_env.py``, ``bench_ppo.py``,
``bench_torchrl.py`` and ``bench_qp.py`` describe their measurement as *tasks* (plain
functions with JSON-serialisable arguments and results) and run them on one or two *targets*:

- :class:`LocalTarget` - the tree this process imports (``mlccst_env.__file__`` is printed);
- :class:`ChildTarget` - ``--baseline REF``: ``git worktree add --detach <tmp> REF`` of the
  repository holding this script, then a persistent worker process ``python <the same script>
  --_worker`` with ``PYTHONPATH=<tmp>`` first on ``sys.path``, so ``import mlccst_env`` loads
  the old tree while the measurement code is the current script's. The worker answers one JSON
  line per request; it prints ``mlccst_env.__file__`` and the run stops if that is not inside
  the worktree. The worktree and the worker are removed at exit (also on Ctrl-C / SIGTERM).

Rounds alternate between the targets (A, B, B, A, A, B, ...) and every figure is a median
over rounds or calls of one run, so slow drift of the machine's load cancels in the ratios.
The processes never run at the same time: the idle one waits on a pipe.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "ChildTarget", "LocalTarget", "add_common_args", "fmt", "growth_exponent", "import_info",
    "open_targets", "order_for_round", "p95", "print_table", "ratio", "run_worker",
]

WORKER_FLAG = "--_worker"


# ------------------------------------------------------------------------ statistics / output
def p95(values: Sequence[float]) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), 95)) if len(values) else math.nan


def median(values: Sequence[float]) -> float:
    return float(np.median(np.asarray(values, dtype=float))) if len(values) else math.nan


def growth_exponent(n_a: float, t_a: float, n_b: float, t_b: float) -> float:
    """log(t_b / t_a) / log(n_b / n_a): 1 is linear in N, 2 quadratic."""
    if not (t_a > 0 and t_b > 0 and n_b != n_a):
        return math.nan
    return math.log(t_b / t_a) / math.log(n_b / n_a)


def ratio(a: float, b: float) -> float:
    return a / b if (b and not math.isnan(a) and not math.isnan(b)) else math.nan


def fmt(value, digits: int = 2, suffix: str = "") -> str:
    """A table cell: '-' for None / NaN, thousands separators for large numbers."""
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return f"{int(value):,}{suffix}"
    v = float(value)
    if math.isnan(v):
        return "-"
    if abs(v) >= 1000:
        return f"{v:,.0f}{suffix}"
    return f"{v:.{digits}f}{suffix}"


def print_table(headers: Sequence[str], rows: Sequence[Sequence], title: str | None = None):
    if title:
        print(f"\n{title}\n")
    print("| " + " | ".join(headers) + " |")
    print("|" + "|".join("---" for _ in headers) + "|")
    for row in rows:
        print("| " + " | ".join(c if isinstance(c, str) else fmt(c) for c in row) + " |")
    sys.stdout.flush()


def order_for_round(targets: Sequence, r: int) -> list:
    """A, B in even rounds, B, A in odd ones (ABBA): first-in-round effects cancel."""
    return list(targets) if r % 2 == 0 else list(reversed(targets))


def met(value: float, limit: float, at_most: bool = True) -> str:
    if value is None or math.isnan(value):
        return "-"
    ok = value <= limit if at_most else value >= limit
    return "yes" if ok else "no"


# ------------------------------------------------------------------------ import probe
def import_info(modules: Sequence[str] = ()) -> dict:
    """Import ``mlccst_env`` (and ``modules``) now; where from and how long it took."""
    t0 = time.perf_counter()
    import importlib

    import mlccst_env

    for m in modules:
        importlib.import_module(m)
    return {"file": str(Path(mlccst_env.__file__).resolve()),
            "version": str(getattr(mlccst_env, "__version__", "?")),
            "import_s": time.perf_counter() - t0,
            "python": sys.version.split()[0], "pid": os.getpid()}


# ------------------------------------------------------------------------ targets
class LocalTarget:
    """Runs the tasks in this process (the tree this interpreter imports)."""

    def __init__(self, tasks: dict[str, Callable], label: str = "current"):
        self.tasks = {"info": import_info, **tasks}
        self.label, self.ref, self.tree = label, None, None

    def call(self, name: str, **kwargs):
        return _jsonable(self.tasks[name](**kwargs))

    def close(self):
        pass


class ChildTarget:
    """Runs the tasks in a worker process whose ``import mlccst_env`` is ``tree``."""

    def __init__(self, script: Path, tree: Path, label: str, ref: str):
        self.label, self.ref, self.tree = label, ref, tree
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(tree)] + (
            [env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        env.pop("PYTHONSTARTUP", None)
        # cwd = the worktree: anything written relative to cwd lands there and goes with it
        self.proc = subprocess.Popen([sys.executable, str(script), WORKER_FLAG],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     env=env, cwd=str(tree), text=True, bufsize=1)

    def call(self, name: str, **kwargs):
        if self.proc.poll() is not None:
            raise RuntimeError(f"{self.label} worker exited with code {self.proc.returncode}")
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps({"task": name, "kwargs": kwargs}) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"{self.label} worker died during task {name!r} "
                               f"(code {self.proc.wait()}); see its stderr above")
        reply = json.loads(line)
        if not reply["ok"]:
            raise RuntimeError(f"{self.label} worker, task {name!r}:\n{reply['error']}")
        return reply["result"]

    def close(self):
        if self.proc.poll() is None:
            with contextlib.suppress(OSError):
                assert self.proc.stdin is not None
                self.proc.stdin.close()  # EOF: the worker's loop ends
            try:  # idle after a normal run: EOF ends it at once; busy after an error: kill
                self.proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def run_worker(tasks: dict[str, Callable]) -> int:
    """The ``--_worker`` loop: one JSON request per stdin line, one JSON reply per line.

    Replies go to a private copy of the original stdout; fd 1 itself is pointed at stderr so
    stray prints (ours, a library's, C code's) cannot corrupt the protocol.
    """
    tasks = {"info": import_info, **tasks}
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent stops us (EOF / kill)
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        try:
            reply = {"ok": True, "result": _jsonable(tasks[req["task"]](**req["kwargs"]))}
        except Exception:  # reported to the parent, which stops the run
            reply = {"ok": False, "error": traceback.format_exc()}
        proto.write(json.dumps(reply) + "\n")
        proto.flush()
    return 0


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, float) and math.isnan(o):
        return None
    return o


# ------------------------------------------------------------------------ worktree
def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


def describe_ref(repo: Path, ref: str) -> str:
    line = _git(repo, "log", "-1", "--format=%h %s", ref)
    return line if len(line) <= 72 else line[:69].rsplit(" ", 1)[0] + " ..."


@contextlib.contextmanager
def baseline_worktree(repo: Path, ref: str) -> Iterator[Path]:
    """A detached worktree of ``ref`` in a temporary directory, removed on exit."""
    try:
        _git(repo, "rev-parse", "--verify", "--quiet", f"{ref}^{{commit}}")
    except subprocess.CalledProcessError:
        raise SystemExit(f"--baseline {ref}: not a commit of {repo}") from None
    tmp = Path(tempfile.mkdtemp(prefix="mlccst-baseline-"))
    tree = tmp / "tree"
    try:
        _git(repo, "worktree", "add", "--detach", str(tree), ref)
        yield tree
    finally:
        with contextlib.suppress(subprocess.CalledProcessError):
            _git(repo, "worktree", "remove", "--force", str(tree))
        shutil.rmtree(tmp, ignore_errors=True)
        with contextlib.suppress(subprocess.CalledProcessError):
            _git(repo, "worktree", "prune")


def add_common_args(ap: argparse.ArgumentParser, rounds: int) -> None:
    ap.add_argument("--baseline", metavar="REF", default=None,
                    help="git ref to measure beside the current tree in the same run, e.g. "
                         "bccb3dd or HEAD~5 (a temporary worktree, removed at exit)")
    ap.add_argument("--repo", type=Path, default=Path(__file__).resolve().parent,
                    help="git repository REF is looked up in (default: the one holding "
                         "this script)")
    ap.add_argument("--rounds", type=int, default=rounds,
                    help="interleaved rounds (current, baseline, baseline, current, ...)")
    ap.add_argument(WORKER_FLAG, action="store_true", help=argparse.SUPPRESS)


@contextlib.contextmanager
def open_targets(args, tasks: dict[str, Callable], script: str,
                 modules: Sequence[str] = ()) -> Iterator[list]:
    """[current] or [current, baseline] (``args.baseline``), each already probed with
    :func:`import_info` (``target.info``); prints where each imports ``mlccst_env`` from."""
    old_term = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, _raise_exit)
    targets: list = []
    with contextlib.ExitStack() as stack:
        try:
            current = LocalTarget(tasks)
            targets.append(current)
            if args.baseline:
                try:
                    repo = Path(_git(args.repo, "rev-parse", "--show-toplevel"))
                except subprocess.CalledProcessError:
                    raise SystemExit(f"--repo {args.repo}: not inside a git repository") \
                        from None
                tree = stack.enter_context(baseline_worktree(repo, args.baseline))
                desc = describe_ref(repo, args.baseline)
                child = ChildTarget(Path(script).resolve(), tree, "baseline", args.baseline)
                stack.callback(child.close)
                child.desc = desc
                targets.append(child)
            for t in targets:
                t.info = t.call("info", modules=list(modules))
            if args.baseline:
                child = targets[1]
                if not Path(child.info["file"]).is_relative_to(child.tree.resolve()):
                    raise RuntimeError(f"the baseline worker imported {child.info['file']}, "
                                       f"not the worktree {child.tree}: is mlccst_env "
                                       f"installed non-editable in site-packages ahead of "
                                       f"PYTHONPATH?")
            print(f"current:  mlccst_env {current.info['version']} from "
                  f"{current.info['file']} (import {current.info['import_s']:.2f} s)")
            if args.baseline:
                child = targets[1]
                print(f"baseline: {child.desc} -> mlccst_env {child.info['version']} from "
                      f"{child.info['file']} (import {child.info['import_s']:.2f} s, "
                      f"worker pid {child.info['pid']})")
            print(f"python {current.info['python']}, {os.cpu_count()} cores, load average "
                  f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}, rounds {args.rounds}")
            sys.stdout.flush()
            yield targets
        finally:
            signal.signal(signal.SIGTERM, old_term)


def _raise_exit(signum, frame):
    raise SystemExit(128 + signum)


def load_average() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())
