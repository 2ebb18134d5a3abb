"""The run directory of a training run: refused unless ``overwrite``, one run id, built beside
``--out`` and swapped in complete, resumable after a crash or Ctrl-C.

A training run is built in a hidden sibling of ``--out``, ``.NAME.mlccst-train-RUNID.partial``
(``train_state.json``: run id, configuration, the process that owns it; ``checkpoints/``,
``tb/``). When training ends, the final model, ``train_summary.json`` and the learning curve
are written there and the directory is swapped in at ``--out`` with its manifest
(``run.json``, kind ``train``; :func:`mlccst_env.experiments.outputs.publish`), exactly as a
rollout's staging directory is. So ``--out`` only ever holds the earlier run untouched or the
new run complete.

A run that fails before its first checkpoint (a bad setting that only the backend finds,
say) removes its partial directory (:meth:`TrainRunDir.abandon`): nothing in it could be
resumed, and it would block the next start into the same ``--out``. If the run stops later
(an error, Ctrl-C, a kill, a machine that goes away), the partial directory stays with its
last checkpoint: ``mlccst train --resume --out DIR``
continues it (:class:`TrainRunDir` with ``resume=True``) with its stored configuration, from
the weights, timestep count, statistics and Lagrange multiplier of the last checkpoint. The
env copies start fresh episodes (seeded with ``seed + timesteps``), so a resumed run is not
bit-identical to one that was never stopped. A new run into the same ``--out`` is refused
while an unfinished one waits there, unless ``overwrite`` (which discards it).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from ..errors import ConfigError
from ..experiments.outputs import RunDirError, check_out, new_run_id, publish, recover, resolve_out
from ..experiments.records import OutputError, read_json, write_json
from ..experiments.workers import pid_alive

__all__ = ["STATE_FILE", "TrainRunDir", "unfinished_runs"]

STATE_FILE = "train_state.json"
_SUFFIX = ".partial"


def unfinished_runs(out: str | Path) -> list[Path]:
    """The partial training directories beside ``out`` (module docstring), oldest first."""
    out = resolve_out(out)
    prefix = f".{out.name}.mlccst-train-"
    if not out.parent.is_dir():
        return []
    return sorted(p for p in out.parent.iterdir()
                  if p.name.startswith(prefix) and p.name.endswith(_SUFFIX) and p.is_dir())


def _owner_alive(path: Path) -> bool:
    try:
        pid = int(read_json(path / STATE_FILE, "training state")["pid"])
    except (ConfigError, KeyError, TypeError, ValueError):
        return False
    return pid != os.getpid() and pid_alive(pid)


class TrainRunDir:
    """Where one training run is built (module docstring).

    :param out: the ``--out`` directory. :param overwrite: replace a finished run there
        and discard an unfinished one. :param resume: continue the unfinished one.

    :meth:`open` returns the stored configuration dict of a resumed run (``None`` for a new
    one) and sets :attr:`path` (the partial directory) and :attr:`run_id`; :meth:`commit`
    swaps the finished run in.
    """

    def __init__(self, out: str | Path, overwrite: bool = False, resume: bool = False):
        if overwrite and resume:
            raise ConfigError("--resume continues the unfinished run in --out and --overwrite "
                              "discards it; give one of them")
        self.out = resolve_out(out)
        self.overwrite, self.resume = bool(overwrite), bool(resume)
        self.path: Path | None = None
        self.run_id: str | None = None

    def open(self, config: dict) -> dict | None:
        """Prepare the partial directory for ``config`` (a ``TrainConfig.to_dict()``);
        returns the stored configuration when resuming, else ``None``."""
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            recover(self.out)
            partial = unfinished_runs(self.out)
            busy = [p for p in partial if _owner_alive(p)]
            if busy:
                raise RunDirError(f"a training process is still writing to --out {self.out} "
                                  f"({busy[0].name}); wait for it or stop it")
            if self.resume:
                return self._resume(partial)
            if partial and not self.overwrite:
                try:
                    state = read_json(partial[-1] / STATE_FILE, "training state")
                except ConfigError as exc:  # a damaged state file: say how to get past it
                    raise RunDirError(f"--out {self.out} has an unfinished training run "
                                      f"whose state is damaged ({exc}); --overwrite discards "
                                      f"it") from None
                if not isinstance(state, dict):
                    state = {}
                raise RunDirError(
                    f"--out {self.out} has an unfinished training run ({state.get('run_id')}, "
                    f"{_done(partial[-1])} timesteps checkpointed); --resume to continue it, "
                    f"or --overwrite to discard it")
            check_out(self.out, "train", self.overwrite)
            for p in partial:
                shutil.rmtree(p)
            self.run_id = new_run_id()
            self.path = self.out.with_name(f".{self.out.name}.mlccst-train-{self.run_id}"
                                           f"{_SUFFIX}")
            self.path.mkdir()
            write_json(self.path / STATE_FILE, {"run_id": self.run_id, "pid": os.getpid(),
                                                "config": config})
        except OSError as exc:
            if isinstance(exc, OutputError):
                raise
            raise OutputError(exc.filename or self.out, exc.strerror or str(exc)) from exc
        return None

    def _resume(self, partial: list[Path]) -> dict:
        if not partial:
            raise RunDirError(f"--resume: no unfinished training run for --out {self.out}")
        self.path = partial[-1]
        state = read_json(self.path / STATE_FILE, "training state")
        if not (isinstance(state, dict) and isinstance(state.get("config"), dict)
                and "run_id" in state):
            raise RunDirError(f"--resume: {self.path / STATE_FILE} is damaged (no run_id or "
                              f"config); start again with --overwrite")
        self.run_id = str(state["run_id"])
        state["pid"] = os.getpid()
        write_json(self.path / STATE_FILE, state)
        return dict(state["config"])

    def commit(self) -> None:
        """Swap the finished run (everything in :attr:`path`) in at ``--out``."""
        if self.path is None or self.run_id is None:  # pragma: no cover - open() first
            raise RuntimeError("TrainRunDir.commit() before open()")
        (self.path / STATE_FILE).unlink(missing_ok=True)
        try:
            check_out(self.out, "train", True)  # still a run or free, never foreign files
            publish(self.path, self.out, self.run_id, "train")
        except OSError as exc:
            if isinstance(exc, OutputError):
                raise
            raise OutputError(self.out, exc.strerror or str(exc)) from exc

    def abandon(self) -> bool:
        """After a failed start: remove the partial directory when it holds no checkpoint
        (nothing to resume), so the same ``--out`` is free for the next run; a run with a
        checkpoint stays for ``--resume``. Returns whether it was removed."""
        if self.path is None or not self.path.is_dir() or _done(self.path):
            return False
        shutil.rmtree(self.path, ignore_errors=True)
        return not self.path.exists()

    def final(self, p: Path) -> Path:
        """Where a path inside the partial directory lives after the commit."""
        if self.path is None:
            return p
        try:
            return self.out / Path(p).relative_to(self.path)
        except ValueError:
            return p


def _done(path: Path) -> int:
    """Timesteps of the latest checkpoint in a partial directory (0 without one)."""
    from .checkpoints import latest_checkpoint

    found = latest_checkpoint(path / "checkpoints")
    return 0 if found is None else found[0]
