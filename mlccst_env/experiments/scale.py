"""The paper's Fig. 4: team sizes x trials x methods, resumable, :func:`run_scale`.

Each trial is a :class:`TrialSpec` run by the pure top-level :func:`run_trial` (no shared
state, picklable in and out), so any executor can run it: ``backend="process"`` (a
:class:`concurrent.futures.ProcessPoolExecutor`, default), ``"serial"`` (in-process, for
tests and debugging) or ``"ray"`` (one Ray task per trial on a local runtime or a cluster at
``address``, :mod:`.ray_backend`, ``docs/cluster.md``; needs ``pip install 'mlccst_env[ray]'``).
Every backend gives the same per-trial metrics for the same spec (timing columns aside).

Files in ``OUT`` (:mod:`.sweepfiles`): ``scale.json`` (the sweep's run id and fixed settings,
checked on resume), ``scale.csv`` (append-only: one flushed, fsynced row per finished trial,
:data:`CSV_COLUMNS` = :data:`TRIAL_COLUMNS` plus ``run_id``; never rewritten), ``scale.png``
(five panels, mean +- std over the ok trials; skipped without the ``viz`` extra) and
``scale.md`` (the table), both rewritten atomically at the end of every call.

Resume: a rerun with the same ``out_dir`` skips every (size, seed, method) already in
``scale.csv``, so a killed sweep loses only the trials that were running. Failed trials (an
exception inside the trial) are recorded with ``status="failed"`` and the error, and are
skipped on resume too unless ``retry_failed=True`` (the new row is appended; the last row of a
trial counts). Sizes, trials and methods may grow between runs; the scenario, steps, dynamics
and shield parameters may not, except while the sweep has no ok trial (then a sweep with the
new settings replaces it). The solver is checked before anything is written.

Interrupts (:mod:`.workers`): Ctrl-C, SIGTERM or SIGHUP stop the sweep within about a second on
every backend: queued trials are cancelled, worker processes terminated, every finished row is
kept, and :class:`~.workers.Interrupted` (a ``KeyboardInterrupt``) is raised. Workers die with
their parent, so even kill -9 of the main process leaves none behind.

Timing note: with several workers the trials share the CPU cores, so ``mean_filter_ms`` is
comparable across sizes and methods of one sweep, not an isolated single-core figure.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError, require
from ..scenarios import scenario_source
from ..shield.params import METHODS, ShieldParams, split_params
from ..shield.qp import check_solver
from ..validation import is_int
from .compare import DEFAULT_METHODS
from .media import Skipped, optional
from .records import markdown_table, write_text
from .sweepfiles import open_sweep
from .trials import TrialSpec, run_trial
from .workers import Interrupted, check_signals, deferred_signals, handle_signals, run_pool

__all__ = ["BACKENDS", "CSV_COLUMNS", "DEFAULT_SIZES", "METRIC_KEYS", "ScaleResult",
           "TRIAL_COLUMNS", "TrialSpec", "aggregate", "make_specs", "run_scale", "run_trial"]

DEFAULT_SIZES = (16, 24, 32, 40, 48, 56, 64)
BACKENDS = ("process", "serial", "ray")
#: per-trial metrics (aggregated over the ok trials as mean and std)
METRIC_KEYS = ("mean_filter_ms", "min_robot_distance", "min_obstacle_distance",
               "final_task_distance", "min_lambda2", "mean_lambda2", "disconnected_fraction",
               "mean_perturbation", "fallbacks", "collisions")
TRIAL_COLUMNS = ("size", "seed", "method", "status", "error", "steps", *METRIC_KEYS[:1],
                 "max_filter_ms", *METRIC_KEYS[1:], "wall_time_s")
#: the ``scale.csv`` header: a trial row plus the sweep's run id
CSV_COLUMNS = (*TRIAL_COLUMNS, "run_id")


def make_specs(sizes: Iterable[int], trials: int, methods: Iterable[str], scenario: str = "paper",
               steps: int = 1500, dynamics: str = "single_integrator",
               params: dict | None = None) -> list[TrialSpec]:
    """The grid sizes x seeds 0..trials-1 x methods, validated (scenario, N, parameters and
    the QP solver, so a bad one fails here rather than in every trial)."""
    if isinstance(methods, str):  # one method by name, not its letters
        methods = [methods]
    bad_sizes = [s for s in sizes if not is_int(s)]
    if bad_sizes:
        raise ConfigError(f"sizes must be integers, got {bad_sizes}")
    sizes, methods = [int(s) for s in sizes], list(methods)
    if not sizes or any(s < 2 for s in sizes):
        raise ConfigError(f"team sizes must be integers >= 2, got {sizes}")
    if not (isinstance(trials, int) and trials >= 1):
        raise ConfigError(f"trials must be an integer >= 1, got {trials!r}")
    bad = [m for m in methods if m not in METHODS]
    if not methods or bad:
        raise ConfigError(f"unknown method(s) {bad or methods}; choose from {', '.join(METHODS)}")
    specs = [TrialSpec(n, seed, m, str(scenario), steps, dynamics, dict(params or {}))
             for n in dict.fromkeys(sizes) for seed in range(trials)
             for m in dict.fromkeys(methods)]
    limit_overrides, _ = split_params(params)
    for n in dict.fromkeys(sizes):  # fail fast, before any worker starts
        TrialSpec(n, 0, methods[0], str(scenario), steps, dynamics,
                  dict(params or {})).rollout_config()
        scenario_source(str(scenario), n, **limit_overrides)  # 'random' is a generator
    if any(m != "none" for m in methods):
        solver = dict(params or {}).get("solver", ShieldParams().solver)
        if not isinstance(solver, str):
            raise ConfigError(f"solver must be a solver name, got {solver!r}")
        check_solver(solver)
    return specs


@dataclass
class ScaleResult:
    """What :func:`run_scale` returns.

    :ivar rows: every trial row in ``scale.csv`` (old and new), plain dicts.
    :ivar stats: :func:`aggregate` of the ok rows (one dict per size and method).
    :ivar ran: trials run by this call; ``skipped``: trials found finished in ``scale.csv``.
    :ivar not_run: trials lost to a broken worker pool or a lost Ray runtime (rerun to
        resume them).
    :ivar run_id: the sweep's run id (``None`` in memory or for a pre-run-id sweep).
    :ivar ignored: ``scale.csv`` lines that did not count (:class:`~.sweepfiles.Sweep`).
    :ivar replaced: the run id of a sweep with other settings and no ok trial that this call
        replaced by a new one, else ``None``.
    :ivar omitted: outputs left out for a missing optional extra (``scale.png``).
    """

    rows: list[dict]
    stats: list[dict]
    markdown: str
    ran: int
    skipped: int
    not_run: int = 0
    paths: dict[str, Path] = field(default_factory=dict)
    run_id: str | None = None
    ignored: int = 0
    replaced: str | None = None
    omitted: list[Skipped] = field(default_factory=list)


def _sweep_settings(spec: TrialSpec) -> dict:
    return {"scenario": spec.scenario, "steps": spec.steps, "dynamics": spec.dynamics,
            "params": spec.params}


def run_scale(sizes: Sequence[int] = DEFAULT_SIZES, trials: int = 10,
              methods: Sequence[str] = DEFAULT_METHODS, scenario: str = "paper",
              steps: int = 1500, dynamics: str = "single_integrator",
              params: dict | None = None, out_dir=None, workers: int | None = None,
              backend: str = "process", retry_failed: bool = False,
              progress: bool = True, figure: bool = True,
              address: str | None = None, overwrite: bool = False) -> ScaleResult:
    """Run the sweep (module docstring); returns rows, per-(size, method) stats and counts.

    :param workers: processes for ``backend="process"`` (default ``os.cpu_count()``); for
        ``"ray"`` the local runtime's CPUs, or the most trials in flight on a cluster.
    :param backend: ``"process"``, ``"serial"`` or ``"ray"``.
    :param address: Ray cluster to join (``"HEAD:6379"``, ``"auto"``); only with
        ``backend="ray"``, ``None`` starts a local Ray runtime.
    :param out_dir: directory for ``scale.csv`` & co; ``None`` keeps everything in memory
        (no resume). A directory holding another kind of run, or foreign files, is refused.
    :param figure: draw ``scale.png`` (with ``out_dir``; skipped without the ``viz`` extra).
    :param overwrite: discard the run in ``out_dir`` and start the sweep afresh (the earlier
        run stays until the new, empty sweep is in place).
    :raises ~.workers.Interrupted: (a ``KeyboardInterrupt``) on Ctrl-C / SIGTERM / SIGHUP,
        after keeping every finished row.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError(f"address {address!r} needs backend='ray', got backend={backend!r}")
    if backend == "ray":
        require("ray", "ray")  # fail before any file is touched
    if not (workers is None or (isinstance(workers, int) and workers >= 1)):
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    specs = make_specs(sizes, trials, methods, scenario, steps, dynamics, params)
    settings = _sweep_settings(specs[0])
    with handle_signals():
        sweep = None if out_dir is None else open_sweep(out_dir, settings, CSV_COLUMNS,
                                                        TRIAL_COLUMNS, overwrite)
        try:
            old = [] if sweep is None else sweep.rows
            done = {(int(r["size"]), int(r["seed"]), str(r["method"])) for r in old
                    if r["status"] == "ok" or not retry_failed}
            pending = [s for s in specs if s.key not in done]
            redo = {s.key for s in pending}
            old = [r for r in old if (r["size"], r["seed"], r["method"]) not in redo]
            new: list[dict] = []
            not_run = _run(pending, sweep, backend, workers, address, progress, new)
        except KeyboardInterrupt as exc:
            where = "" if sweep is None else f" and kept in {sweep.out / 'scale.csv'}"
            raise Interrupted(getattr(exc, "signum", signal.SIGINT),
                              f"interrupted by {signal.Signals(getattr(exc, 'signum', 2)).name}"
                              f"; {len(new)} trial(s) finished{where}; rerun the same command "
                              f"to resume") from None
        finally:
            if sweep is not None:
                sweep.close()
    rows = old + new
    stats = aggregate(rows)
    md = scale_markdown(stats, settings)
    res = ScaleResult(rows, stats, md, len(new), len(specs) - len(pending), not_run)
    if sweep is not None:
        out = sweep.out
        res.run_id, res.ignored, res.replaced = sweep.run_id, sweep.ignored, sweep.replaced
        res.paths["csv"] = out / "scale.csv"
        if stats and figure:
            from .plots import scale_figure

            r_safe = scenario_source(str(scenario), specs[0].size,
                                     **split_params(params)[0]).limits.r_safe
            fig, skip = optional("scale.png", "viz", scale_figure, stats, out / "scale.png",
                                 r_safe)
            if fig is not None:
                res.paths["figure"] = fig
            else:
                res.omitted.append(skip)
        res.paths["markdown"] = write_text(out / "scale.md", md)
    return res


def _run(pending, sweep, backend, workers, address, progress, new: list[dict]) -> int:
    """Run the pending trials on ``backend``, logging each row as it finishes (to ``sweep``
    and ``new``); returns how many did not run (a lost worker pool or Ray runtime)."""
    from tqdm.auto import tqdm

    bar = tqdm(total=len(pending), disable=not progress, unit="trial", desc="scale")

    def finish(row):
        with deferred_signals():  # on disk and counted, or neither
            new.append(row if sweep is None else sweep.append(row))
        bar.update(1)
        bar.set_postfix_str(f"N={row['size']} {row['method']} seed={row['seed']} "
                            f"{row['status']}")

    not_run = 0
    try:
        if not pending:
            pass  # a finished sweep starts no worker or runtime
        elif backend == "ray":
            from .ray_backend import run_ray

            not_run = run_ray(pending, run_trial, finish, workers, address)
        elif backend == "serial" or workers == 1:
            for spec in pending:
                check_signals()
                finish(run_trial(spec))
        else:
            # large trials first, so the last stragglers are short ones
            order = sorted(pending, key=lambda s: -s.size)
            not_run = run_pool(order, run_trial, finish, workers or os.cpu_count() or 1)
    finally:
        bar.close()
    return not_run


def aggregate(rows: Sequence[dict]) -> list[dict]:
    """Mean and std (population, ddof = 0) of :data:`METRIC_KEYS` per (size, method).

    Only ``status == "ok"`` rows enter the statistics; ``trials`` counts all rows and ``ok``
    the usable ones. Keys: ``size``, ``method``, ``trials``, ``ok``, ``<metric>_mean``,
    ``<metric>_std``, plus ``fallbacks_total`` and ``collisions_total``.
    """
    groups: dict[tuple[int, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((int(r["size"]), str(r["method"])), []).append(r)
    out = []
    rank = {m: k for k, m in enumerate(METHODS)}
    for (size, method), rs in sorted(groups.items(),
                                     key=lambda kv: (kv[0][0], rank.get(kv[0][1], 99))):
        ok = [r for r in rs if r["status"] == "ok"]
        s = {"size": size, "method": method, "trials": len(rs), "ok": len(ok)}
        for k in METRIC_KEYS:
            v = np.array([float(r[k]) for r in ok if r.get(k) is not None], dtype=float)
            s[f"{k}_mean"] = float(v.mean()) if len(v) else float("nan")
            s[f"{k}_std"] = float(v.std()) if len(v) else float("nan")
        s["fallbacks_total"] = int(sum(int(r["fallbacks"]) for r in ok))
        s["collisions_total"] = int(sum(int(r["collisions"]) for r in ok))
        out.append(s)
    return out


_MD_COLUMNS = (("mean_filter_ms", "filter ms/step", ".1f"),
               ("min_robot_distance", "min D robots [m]", ".4f"),
               ("min_obstacle_distance", "min D obstacles [m]", ".4f"),
               ("final_task_distance", "final D_ave [m]", ".3f"),
               ("mean_lambda2", "mean λ2", ".3f"),
               ("disconnected_fraction", "disconnected frac.", ".3f"),
               ("mean_perturbation", "mean perturbation", ".4f"))


def scale_markdown(stats: Sequence[dict], settings: dict | None = None) -> str:
    """The scale table: mean ± std per size and method."""
    rows = []
    for s in stats:
        row = {"size": s["size"], "method": s["method"], "ok": f"{s['ok']}/{s['trials']}",
               "fallbacks": s["fallbacks_total"], "collisions": s["collisions_total"]}
        for k, _, d in _MD_COLUMNS:
            m, sd = s[f"{k}_mean"], s[f"{k}_std"]
            row[k] = f"{m:{d}} ± {sd:{d}}" if np.isfinite(m) else "n/a"
        rows.append(row)
    cols = [("size", "N"), ("method", "method"), ("ok", "ok"),
            *[(k, h) for k, h, _ in _MD_COLUMNS], ("fallbacks", "fallbacks"),
            ("collisions", "collision steps")]
    head = ""
    if settings:
        head = (f"Scenario `{settings['scenario']}`, {settings['steps']} steps, dynamics "
                f"{settings['dynamics']}; mean ± std over the ok trials (seeds 0..T-1).\n\n")
    return head + markdown_table(rows, cols)
