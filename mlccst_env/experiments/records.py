"""Plain records on disk: CSV rows (list of dicts, pandas-free) and strict JSON, all written
crash-safely.

Every whole-file writer here (:func:`write_csv`, :func:`write_json`, :func:`write_text`, and
any writer wrapped in :func:`atomic_path`) writes a temporary file in the target's folder
(``.NAME.tmp-XXXX.EXT``, same suffix so format-sniffing writers still work), fsyncs it and
renames it over the target: a reader sees the old file or the new one, never a mix. A disk
error (full disk, file size limit, permissions) raises :class:`OutputError` naming the file.

:class:`CsvAppender` is the one exception: an append-only log (``scale.csv``) that never
rewrites what is there; :func:`read_csv` reads it back, dropping a line cut by a kill.

Non-finite floats (``inf`` when a scenario has no obstacles) are written to JSON as ``null``
so the files stay strict JSON; CSV keeps Python's ``inf``/``nan`` spelling, which
:func:`read_csv` turns back into floats.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import secrets
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..errors import ConfigError, MLCCSTError

__all__ = ["CsvAppender", "CsvLines", "ForeignHeaderError", "OutputError", "atomic_path",
           "check_unlocked", "fsync_dir", "jsonable", "markdown_table", "read_csv",
           "read_csv_lines", "read_json", "write_csv", "write_json", "write_text"]


class OutputError(MLCCSTError, OSError):
    """Writing an output file failed (disk full, size limit, permissions); names the file.

    :ivar path: the file that could not be written; ``reason``: the OS's words.
    """

    def __init__(self, path: str | Path, reason: str):
        super().__init__(f"cannot write {path}: {reason}")
        self.path, self.reason = Path(path), reason


class ForeignHeaderError(ConfigError):
    """A CSV to append to starts with another header than expected."""


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def fsync_dir(path: Path) -> None:
    """Make a rename inside ``path`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success fsync it and rename it to ``path``.

    On an exception the temporary file is removed and ``path`` is untouched; an ``OSError``
    becomes :class:`OutputError` naming ``path``.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{secrets.token_hex(4)}{path.suffix}")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(path, _reason(exc)) from exc
    finally:
        if tmp.exists():
            tmp.unlink()
    fsync_dir(path.parent)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


def _cell(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, str):
        return " ".join(v.splitlines())  # one record per line, always
    return v


def _line(values: Sequence[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


def write_csv(path: str | Path, rows: Iterable[dict], columns: Sequence[str]) -> Path:
    """Write dict rows with a header (missing keys -> empty cells), atomically."""
    path = Path(path)
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        fh.write(_line(columns))
        for row in rows:
            fh.write(_line([_cell(row.get(k, "")) for k in columns]))
    return path


class CsvAppender:
    """Append-only CSV log: one flushed and fsynced line per :meth:`append`, never rewritten.

    A new or empty file gets the header ``columns``. An existing file must start with
    ``columns`` or one of the ``accept`` headers (then rows are written in that layout), else
    :class:`~mlccst_env.errors.ConfigError` is raised before anything is written. A file cut
    by a kill (no newline at the end) gets a newline first, so the fragment stays a line of
    its own that :func:`read_csv` drops. On POSIX an exclusive ``flock`` is held while open, so
    a second appender to the same file (another sweep in the same folder) is refused.
    """

    def __init__(self, path: str | Path, columns: Sequence[str],
                 accept: Sequence[Sequence[str]] = ()):
        self.path = Path(path)
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError(self.path, _reason(exc)) from exc
        try:
            _lock(self._fd, self.path)
            self.columns = list(columns)
            if os.fstat(self._fd).st_size == 0:
                self._write(_line(self.columns))
            else:
                lines = read_csv_lines(self.path)
                header = lines.header
                if header == list(columns):
                    pass
                elif header in [list(a) for a in accept]:
                    self.columns = header
                else:
                    shown = ",".join(header or [])[:80]
                    raise ForeignHeaderError(
                        f"{self.path} has a foreign header ({shown!r}), not the columns "
                        f"{','.join(columns)[:80]}...; it was not written by this sweep")
                if lines.cut:
                    self._write("\n")
        except BaseException:
            os.close(self._fd)
            raise

    def _write(self, text: str) -> None:
        data = text.encode()
        try:
            while data:  # one write() for a line on a local file system
                data = data[os.write(self._fd, data):]
            os.fsync(self._fd)
        except OSError as exc:
            raise OutputError(self.path, _reason(exc)) from exc

    def append(self, row: dict) -> None:
        self._write(_line([_cell(row.get(k, "")) for k in self.columns]))

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _lock(fd: int, path: Path) -> None:
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise ConfigError(f"{path} is in use by another running process (a sweep into the "
                          f"same --out?); wait for it or use another --out") from None
    except OSError:  # no locks on this file system (ENOLCK on some NFS): go on unlocked
        pass


def check_unlocked(path: str | Path) -> None:
    """Raise ``ConfigError`` if a :class:`CsvAppender` in another process holds ``path``."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        _lock(fd, Path(path))
    finally:
        os.close(fd)  # releases the probe lock


def _parse(v: str) -> Any:
    if v == "":
        return None
    for kind in (int, float):
        try:
            return kind(v)
        except ValueError:
            pass
    return v


class CsvLines(NamedTuple):
    """What :func:`read_csv_lines` found."""

    header: list[str] | None
    rows: list[dict]
    cut: bool  #: the file did not end with a newline (a write cut by a kill)
    dropped: int  #: lines dropped as damaged (cut, wrong cell count, NUL bytes)


def read_csv_lines(path: str | Path) -> CsvLines:
    """Header and rows of a CSV written by this module, tolerant of crash damage.

    Each newline-terminated line is one record (the writers never put a newline in a cell).
    A last line without its newline (a write cut by a kill), lines with the wrong number of
    cells and lines with NUL bytes are dropped and counted. Undecodable bytes are replaced,
    not fatal. ``header`` is ``None`` for a missing or empty file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return CsvLines(None, [], False, 0)
    except OSError as exc:
        raise MLCCSTError(f"cannot read {path}: {_reason(exc)}") from exc
    cut = bool(data) and not data.endswith(b"\n")
    lines = data.decode("utf-8", errors="replace").split("\n")
    dropped = int(cut and bool(lines[-1]))
    lines = lines[:-1]  # the text after the last newline: empty, or a cut line
    if not lines:
        return CsvLines(None, [], cut, dropped)
    header = next(csv.reader([lines[0]]), [])
    rows = []
    for line in lines[1:]:
        if not line.strip():
            continue
        try:
            cells = next(csv.reader([line])) if "\0" not in line else []
        except csv.Error:
            cells = []
        if len(cells) == len(header):
            rows.append({k: _parse(v) for k, v in zip(header, cells, strict=True)})
        else:
            dropped += 1
    return CsvLines(header, rows, cut, dropped)


def read_csv(path: str | Path) -> list[dict]:
    """Rows of a CSV as dicts with ints/floats parsed back (empty cell -> ``None``).

    A missing file gives ``[]``; damaged lines are dropped (see :func:`read_csv_lines`).
    """
    return read_csv_lines(path).rows


def jsonable(obj: Any) -> Any:
    """Recursively convert numpy types, tuples and non-finite floats (-> None) for JSON."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as strict, indented JSON, atomically."""
    return write_text(path, json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n")


def read_json(path: str | os.PathLike, what: str = "file") -> Any:
    """Parse a JSON file; a missing, unreadable or invalid file raises ``ConfigError``
    naming it and ``what`` it should have been."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{what} {str(path)!r} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        msg = exc.strerror if isinstance(exc, OSError) else exc
        raise ConfigError(f"{what} {str(path)!r} is not readable JSON: {msg}") from None


def _fmt(v: Any, digits: int = 4) -> str:
    if isinstance(v, float):
        return f"{v:.{digits}g}" if math.isfinite(v) else str(v)
    return "" if v is None else str(v)


def markdown_table(rows: Sequence[dict], columns: Sequence[tuple[str, str]]) -> str:
    """A Markdown table; ``columns`` is ``[(key, header), ...]``; floats to 4 significant digits."""
    head = "| " + " | ".join(h for _, h in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(_fmt(r.get(k)) for k, _ in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body]) + "\n"
