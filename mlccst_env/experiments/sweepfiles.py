"""A sweep's files: ``scale.json`` (manifest) and ``scale.csv`` (append-only trial log).

:func:`open_sweep` is the only way :func:`~.scale.run_scale` touches ``OUT``:

- **new** (a missing or empty ``OUT``, or ``overwrite``): ``scale.json`` (``run_id``,
  ``settings``, versions) and a header-only ``scale.csv`` are staged and swapped in together
  (:class:`~.outputs.Staging`), replacing an earlier run only when it is complete;
- **resume** (``OUT`` holds a sweep): ``scale.json`` is read and checked, ``scale.csv`` is
  opened for appending (locked, header checked: a foreign header is an error, nothing is
  written), and its rows of this sweep (``run_id`` column equal to ``scale.json``'s) are read.
  Lines cut by a kill, damaged lines and rows of other run ids are ignored, never rewritten.
  For a trial logged more than once (``retry_failed``) the last row counts.
- **replace a sweep that has no result**: when the stored settings differ and the sweep has
  *no ok row* (nothing but failed trials, e.g. a bad solver stored by an older version, or no
  row yet), the sweep is replaced by a new one with the new settings, exactly as
  ``overwrite`` would (nothing of value is lost; :attr:`Sweep.replaced` names the old run).
  With an ok row, other settings are refused.

Sweeps written before run ids existed (no ``run_id`` in ``scale.json``, ``scale.csv`` without
the column) are resumed in their own format when the settings match.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from .._version import __version__
from ..errors import ConfigError
from .outputs import Staging, check_out, inspect_out, recover, resolve_out
from .records import (
    CsvAppender,
    ForeignHeaderError,
    OutputError,
    check_unlocked,
    jsonable,
    read_csv_lines,
    read_json,
    write_json,
)

__all__ = ["SCALE_CSV", "SCALE_JSON", "Sweep", "open_sweep"]

SCALE_JSON, SCALE_CSV = "scale.json", "scale.csv"


@dataclass
class Sweep:
    """An open sweep directory (:func:`open_sweep`); close it with :meth:`close`.

    :ivar rows: the rows of this sweep already in ``scale.csv`` (one per trial, last wins).
    :ivar ignored: ``scale.csv`` lines that do not count (cut or damaged lines, rows of other
        run ids, earlier rows of a trial logged again).
    :ivar replaced: the run id of the sweep (with no ok trial) that this call replaced
        because its settings differed (``"unknown"`` for a pre-run-id sweep), else ``None``.
    """

    out: Path
    run_id: str | None
    settings: dict
    appender: CsvAppender
    rows: list[dict] = field(default_factory=list)
    ignored: int = 0
    replaced: str | None = None

    def append(self, row: dict) -> dict:
        """Log one finished trial (with this sweep's run id); returns the row as logged."""
        row = dict(row, run_id=self.run_id) if self.run_id else dict(row)
        self.appender.append(row)
        return row

    def close(self) -> None:
        self.appender.close()


def _settings_json(settings: dict) -> dict:
    return json.loads(json.dumps(jsonable(settings)))


def _manifest(run_id: str, settings: dict, replaces: str | None = None) -> dict:
    return {"run_id": run_id, "kind": "scale", "mlccst_env": __version__,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "settings": settings, "replaces": replaces}


def _load_manifest(out: Path) -> dict:
    path = out / SCALE_JSON
    hint = f"the sweep in {out} cannot be resumed; use another --out, or --overwrite"
    try:
        meta = read_json(path, "sweep file")
    except ConfigError as exc:
        raise ConfigError(f"{exc}; {hint}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("settings"), dict):
        raise ConfigError(f"{path} is not a sweep file (no 'settings' object); {hint}")
    rid = meta.get("run_id")
    if rid is not None and not (isinstance(rid, str) and rid):
        raise ConfigError(f"{path} has a bad run_id {rid!r}; {hint}")
    return meta


def _valid(r: dict, run_id: str | None) -> bool:
    return (isinstance(r.get("size"), int) and isinstance(r.get("seed"), int)
            and isinstance(r.get("method"), str) and r.get("status") in ("ok", "failed")
            and (run_id is None or r.get("run_id") == run_id))


def _rows_of(rows: list[dict], run_id: str | None) -> tuple[list[dict], int]:
    """This sweep's rows, one per (size, seed, method), the last one winning."""
    last: dict[tuple, dict] = {}
    for r in rows:
        if _valid(r, run_id):
            key = (r["size"], r["seed"], r["method"])
            last.pop(key, None)
            last[key] = r
    return list(last.values()), len(rows) - len(last)


def open_sweep(out: str | Path, settings: dict, columns, legacy_columns,
               overwrite: bool = False) -> Sweep:
    """Create or resume the sweep in ``out`` (module docstring) with ``settings``.

    :param columns: the ``scale.csv`` header (trial columns plus ``run_id``).
    :param legacy_columns: the header of sweeps written before run ids (resumed as is).
    :raises ConfigError: foreign files, another kind of run, other settings with ok rows, a
        damaged ``scale.json`` or a foreign ``scale.csv`` header (without ``overwrite``).
    """
    out = resolve_out(out)
    settings = _settings_json(settings)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        recover(out)
    except OSError as exc:
        raise OutputError(exc.filename or out, exc.strerror or str(exc)) from exc
    st = inspect_out(out)
    replaces = None
    if st.state == "run" and st.kind == "scale" and not overwrite:
        sweep = _resume(out, settings, columns, legacy_columns)
        if not isinstance(sweep, str):
            return sweep
        replaces, overwrite = sweep, True  # other settings, no ok trial: start afresh
    check_out(out, "scale", overwrite)  # refuses foreign files, other runs without overwrite
    check_unlocked(out / SCALE_CSV)  # no sweep is running in the run to be replaced
    with Staging(out, "scale", overwrite) as stage:
        write_json(stage.path / SCALE_JSON, _manifest(stage.run_id, settings, replaces))
        CsvAppender(stage.path / SCALE_CSV, columns).close()
        stage.commit(manifest=False)
    fresh = _resume(out, settings, columns, legacy_columns)
    if isinstance(fresh, str):  # cannot happen: the new sweep has these settings
        raise ConfigError(f"{out}: the sweep just written has other settings")
    fresh.replaced = replaces
    return fresh


def _resume(out: Path, settings: dict, columns, legacy_columns) -> Sweep | str:
    """The open sweep; or, when its settings differ and it has no ok row, the run id to
    replace (the caller starts a new sweep)."""
    meta = _load_manifest(out)
    run_id = meta.get("run_id")
    accept = [legacy_columns] if run_id is None else []
    try:
        appender = CsvAppender(out / SCALE_CSV, columns, accept=accept)
    except ForeignHeaderError as exc:
        raise ConfigError(f"{exc}; use another --out, or --overwrite to start again") from None
    try:
        lines = read_csv_lines(out / SCALE_CSV)
        rows, ignored = _rows_of(lines.rows, run_id)
        ok = sum(r["status"] == "ok" for r in rows)
        if meta["settings"] != settings:
            if not ok:
                appender.close()
                return run_id or "unknown"
            changed = {k: (meta["settings"].get(k), v) for k, v in settings.items()
                       if meta["settings"].get(k) != v}
            diff = ", ".join(f"{k}: stored {a!r}, asked {b!r}" for k, (a, b) in changed.items())
            raise ConfigError(f"{out} holds a sweep with other settings ({diff}) and {ok} ok "
                              f"trial(s); use another --out, or --overwrite to discard it")
    except BaseException:
        appender.close()
        raise
    return Sweep(out, run_id, settings, appender, rows, ignored + lines.dropped)
