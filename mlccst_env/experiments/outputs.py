"""Output directories: one run per ``--out``, a run id in every file, all-or-nothing writes.

**What a run directory is.** ``run_rollout``, ``run_compare``, ``train``, ``evaluate`` and
``run_maps`` write ``run.json`` last (the manifest: ``run_id``, ``kind``, ``created_utc``,
package version and, per file, its size and SHA-256); ``run_scale`` keeps its sweep manifest
in ``scale.json``. A directory *holds a run* when it contains one of :data:`MARKERS`:
``run.json``, or a file that also marks runs written before ``run.json`` existed or cut
short by a crash (``summary.json``, ``compare.json``, ``scale.json``, ``metrics.csv``,
``scale.csv``, ``train_summary.json``, ``eval_summary.json``, ``maps.json``), or a compare
run without its ``compare.json`` (a crash, an older version): nothing but method folders
(:data:`~mlccst_env.shield.params.METHODS`), at least one with a marker, and the compare's
figures. A folder *of* runs (``models/`` holding ``ppo_a/``, ``ppo_b/`` and notes) is not a
run. A missing or empty directory is free. Any other non-empty directory is *foreign* and is
never written into or deleted, even with ``overwrite``.

**Overwrite.** An ``--out`` that holds a run is refused unless ``overwrite=True`` (or, for a
sweep with the same settings, the resume applies). Overwrite does not delete first: the new
run is built in a hidden sibling ``.NAME.mlccst-PID-RUNID.tmp`` and swapped in when complete
(on Linux ``renameat2(RENAME_EXCHANGE)``, one atomic step; elsewhere two renames, undone by the
next run if a crash falls between them); then the earlier run is deleted. So nothing of the
earlier run (old GIFs, snapshots, method folders) survives an overwrite, and a kill -9 at any
moment leaves at ``--out`` either the earlier run untouched or the new run complete. Stale
staging siblings of dead processes are removed by the next run into the same ``--out``.

**Run id.** :func:`new_run_id` (``YYYYmmddTHHMMSSZ-xxxxxxxx``, sortable, unique) is stored in
``run.json``, ``summary.json``, ``compare.json``, the ``run_id`` column of ``metrics.csv`` and
``scale.csv``, the scalar array ``run_id`` of ``trajectory.npz`` and ``scale.json``; images are
tied to it by their hash in ``run.json``. :func:`verify_run` checks a directory against its
manifest.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import secrets
import shutil
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from .._version import __version__
from ..errors import ConfigError
from ..shield.params import METHODS
from .records import OutputError, fsync_dir, read_json, write_json
from .workers import pid_alive

__all__ = ["MARKERS", "RUN_FILE", "OutState", "RunDirError", "Staging", "check_out",
           "inspect_out", "new_run_id", "publish", "recover", "resolve_out", "verify_run"]

RUN_FILE = "run.json"
#: files whose presence marks a directory as holding a run (see the module docstring)
MARKERS = (RUN_FILE, "summary.json", "compare.json", "scale.json", "metrics.csv", "scale.csv",
           "train_summary.json", "eval_summary.json", "maps.json")
_KIND_OF = {"scale.json": "scale", "scale.csv": "scale", "compare.json": "compare",
            "train_summary.json": "train", "eval_summary.json": "eval",
            "summary.json": "rollout", "metrics.csv": "rollout", "maps.json": "maps"}


#: what a compare run writes beside its method folders (``compare.json`` marks it already)
_COMPARE_FILES = ("compare.png", "compare.md", "snapshots.png")


class RunDirError(ConfigError):
    """``--out`` holds another run (and no overwrite / resume applies) or foreign files."""


def new_run_id() -> str:
    """A sortable, unique run id: UTC time plus 8 random hex digits."""
    return f"{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}-{secrets.token_hex(4)}"


@dataclass(frozen=True)
class OutState:
    """What :func:`inspect_out` found: ``state`` is ``"free"``, ``"run"`` or ``"foreign"``;
    for a run, ``kind`` (``"rollout"``, ``"compare"``, ``"scale"``) and ``run_id`` (``None``
    when not recorded)."""

    state: str
    kind: str | None = None
    run_id: str | None = None


def resolve_out(out: str | Path) -> Path:
    """The absolute ``--out``; a symlink is followed, so the swap replaces the real folder.
    An empty name (which would mean the working directory) is refused."""
    if not str(out).strip():
        raise RunDirError("--out must name a directory, got an empty path (use '.' for the "
                          "working directory)")
    out = Path(out).absolute()
    return out.resolve() if out.is_symlink() else out


def inspect_out(out: str | Path) -> OutState:
    """Classify ``out`` (module docstring); a path that is a file raises :class:`RunDirError`."""
    out = Path(out)
    if not out.exists():
        return OutState("free")
    if not out.is_dir():
        raise RunDirError(f"--out {out} is a file, not a directory")
    names = {p.name for p in out.iterdir()}
    if not names:
        return OutState("free")
    if RUN_FILE in names:
        try:
            man = read_json(out / RUN_FILE, "run manifest")
            return OutState("run", str(man["kind"]), str(man["run_id"]))
        except (ConfigError, TypeError, KeyError):
            return OutState("run", "unknown")  # damaged manifest: still somebody's run
    for name, kind in _KIND_OF.items():
        if name in names:
            return OutState("run", kind)
    if _is_compare_without_manifest(out, names):
        return OutState("run", "compare")
    return OutState("foreign")


def _is_compare_without_manifest(out: Path, names: set[str]) -> bool:
    """Only method folders and a compare's figures, and a marker in one of the folders."""
    folders = names & set(METHODS)
    if not folders or not names - folders <= set(_COMPARE_FILES):
        return False
    return all((out / n).is_dir() for n in folders) and any(
        (out / n / m).exists() for n in folders for m in MARKERS)


def check_out(out: str | Path, kind: str, overwrite: bool) -> OutState:
    """Refuse an ``out`` that holds another run (unless ``overwrite``) or foreign files."""
    st = inspect_out(out)
    if st.state == "foreign":
        raise RunDirError(f"--out {out} holds files that are not an mlccst run; choose a new "
                          f"or empty directory (it is never cleared, even with --overwrite)")
    if st.state == "run" and not overwrite:
        what = f"a {st.kind} run" + (f" ({st.run_id})" if st.run_id else "")
        raise RunDirError(f"--out {out} holds {what}; use another --out, or --overwrite to "
                          f"replace it")
    return st


def _siblings(out: Path):
    """``(path, pid, suffix)`` of this out's staging (``.tmp``) and set-aside (``.old``) dirs."""
    prefix = f".{out.name}.mlccst-"
    if not out.parent.is_dir():
        return
    for p in out.parent.iterdir():
        if not p.name.startswith(prefix):
            continue
        pid, _, rest = p.name[len(prefix):].partition("-")
        if pid.isdigit() and rest.endswith((".tmp", ".old")):
            yield p, int(pid), rest[-4:]


def recover(out: Path) -> None:
    """Undo what a killed run left beside ``out``: put a set-aside earlier run back (a crash
    between the two renames of the portable swap), remove dead processes' staging dirs."""
    for p, pid, suffix in sorted(_siblings(out), key=lambda s: s[2] != ".old"):
        if pid_alive(pid) and pid != os.getpid():
            continue  # a run in progress
        if suffix == ".old" and (not out.exists() or not any(out.iterdir())):
            if out.exists():
                out.rmdir()
            os.rename(p, out)
        else:
            shutil.rmtree(p, ignore_errors=True)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); ``False`` where not supported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (38, 22, 95):  # ENOSYS, EINVAL, EOPNOTSUPP: kernel or file system lacks it
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(staging: Path, out: Path) -> None:
    """Make ``staging`` the directory at ``out``; delete what was there (module docstring)."""
    if out.exists() and not any(out.iterdir()):
        out.rmdir()  # an empty --out (just created by the user) is replaced
    if not out.exists():
        os.rename(staging, out)
    elif _exchange(staging, out):
        shutil.rmtree(staging)  # now holds the earlier run
    else:  # two renames; recover() finishes the job if a crash falls in between
        old = staging.with_name(staging.name[:-4] + ".old")
        os.rename(out, old)
        os.rename(staging, out)
        shutil.rmtree(old)
    fsync_dir(out.parent)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class Staging:
    """Build a run in a hidden sibling of ``out`` and swap it in on :meth:`commit`.

    ``with Staging(out, "rollout", overwrite) as st:`` checks ``out`` (:func:`check_out`),
    creates ``st.path``; the caller writes there and calls ``st.commit()``. Leaving the block
    without a commit (an error, Ctrl-C) deletes the staging dir and leaves ``out`` as it was.
    An :class:`~.records.OutputError` raised inside names the final path, not the staging one.
    """

    def __init__(self, out: str | Path, kind: str, overwrite: bool = False,
                 run_id: str | None = None):
        self.out = resolve_out(out)
        self.kind, self.overwrite = kind, overwrite
        self.run_id = run_id or new_run_id()
        self.path = self.out.with_name(f".{self.out.name}.mlccst-{os.getpid()}-"
                                       f"{self.run_id}.tmp")
        self.committed = False
        self.previous: OutState | None = None

    def __enter__(self) -> Staging:
        try:
            for parent in self.out.parents:  # "--out notes.txt/run": say which is a file
                if parent.exists() and not parent.is_dir():
                    raise RunDirError(f"--out {self.out}: {parent} is a file, not a directory")
            self.out.parent.mkdir(parents=True, exist_ok=True)
            recover(self.out)
            self.previous = check_out(self.out, self.kind, self.overwrite)
            self.path.mkdir()
        except OSError as exc:
            raise OutputError(exc.filename or self.out, exc.strerror or str(exc)) from exc
        return self

    def final(self, p: str | Path) -> Path:
        """Where a path inside the staging dir lives after the commit."""
        p = Path(p)
        try:
            return self.out / p.relative_to(self.path)
        except ValueError:
            return p

    def commit(self, manifest: bool = True) -> None:
        """Write ``run.json`` (unless ``manifest=False``) and swap the run into place."""
        try:
            publish(self.path, self.out, self.run_id, self.kind, manifest)
        except OutputError as exc:
            raise OutputError(self.final(exc.path), exc.reason) from exc
        except OSError as exc:
            raise OutputError(self.out, exc.strerror or str(exc)) from exc
        self.committed = True

    def __exit__(self, typ, exc, tb):
        if not self.committed:
            shutil.rmtree(self.path, ignore_errors=True)
        if isinstance(exc, OutputError) and exc.path != self.final(exc.path):
            raise OutputError(self.final(exc.path), exc.reason) from exc
        return False


def publish(staging: Path, out: Path, run_id: str, kind: str, manifest: bool = True) -> None:
    """Write the manifest ``run.json`` of ``staging`` (every file with its size and
    SHA-256; unless ``manifest=False``) and swap it in at ``out`` (module docstring)."""
    if manifest:
        files = {str(p.relative_to(staging)): {"bytes": p.stat().st_size, "sha256": _digest(p)}
                 for p in sorted(staging.rglob("*")) if p.is_file()}
        write_json(staging / RUN_FILE, {
            "run_id": run_id, "kind": kind, "mlccst_env": __version__,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "files": files})
    fsync_dir(staging)
    _swap_in(staging, out)


def verify_run(out: str | Path) -> dict:
    """Check that ``out`` is one complete run: ``run.json`` present and every file it lists
    there with its size and hash (no others but ``run.json``); returns the manifest.

    :raises RunDirError: naming the first missing, changed or extra file.
    """
    out = Path(out)
    man = read_json(out / RUN_FILE, "run manifest")
    files = man.get("files", {})
    for name, meta in files.items():
        p = out / name
        if not p.is_file() or p.stat().st_size != meta["bytes"] or _digest(p) != meta["sha256"]:
            raise RunDirError(f"{p} is missing or differs from {out / RUN_FILE}")
    extra = sorted(str(p.relative_to(out)) for p in out.rglob("*")
                   if p.is_file() and p.name != RUN_FILE and str(p.relative_to(out)) not in files)
    if extra:
        raise RunDirError(f"{out} holds files that are not part of run {man['run_id']}: {extra}")
    return man
