"""Experiments that reproduce the paper's Result section, callable from Python.

- :func:`run_rollout` - one episode, per-step metrics, summary, trajectory, GIF, snapshots;
- :func:`run_compare` - the same scenario and seed under several methods (Fig. 3, Fig. 1);
- :func:`run_scale` - team sizes x trials x methods in worker processes or on a Ray cluster
  (``backend="ray"``), resumable (Fig. 4),
  built on the pure per-trial function :func:`run_trial`.

Every function returns plain records (lists of dicts) as well as the paths it wrote, so a
notebook needs no pandas::

    from mlccst_env.experiments import RolloutConfig, run_rollout
    res = run_rollout(RolloutConfig(num_robots=16, steps=300, method="mlccst"), out_dir="runs/a")
    res.summary["aggregates"]["disconnected_steps"], res.records[-1]["task_distance"]

Output directories hold one run each, written all-or-nothing with one run id in every file
(:mod:`.outputs`; ``overwrite=True`` replaces an earlier run); sweeps append to ``scale.csv``
and stop promptly on Ctrl-C / SIGTERM (:mod:`.workers`). Optional extras (``viz``) only add
figures: without them those are skipped and listed in the results' ``skipped``/``omitted``.

The ``mlccst`` command line (``mlccst_env.cli``) is a thin layer over these functions.
"""

from .compare import DEFAULT_METHODS, CompareResult, run_compare
from .config import RolloutConfig, parse_param, parse_snapshots
from .outputs import RunDirError, verify_run
from .records import OutputError, read_csv
from .rollout import METRIC_COLUMNS, RolloutResult, comparable, run_rollout, summarize
from .scale import (
    CSV_COLUMNS,
    DEFAULT_SIZES,
    TRIAL_COLUMNS,
    ScaleResult,
    TrialSpec,
    aggregate,
    make_specs,
    run_scale,
    run_trial,
)
from .workers import Interrupted

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_METHODS",
    "DEFAULT_SIZES",
    "METRIC_COLUMNS",
    "TRIAL_COLUMNS",
    "CompareResult",
    "Interrupted",
    "OutputError",
    "RolloutConfig",
    "RolloutResult",
    "RunDirError",
    "ScaleResult",
    "TrialSpec",
    "aggregate",
    "comparable",
    "make_specs",
    "parse_param",
    "parse_snapshots",
    "read_csv",
    "run_compare",
    "run_rollout",
    "run_scale",
    "run_trial",
    "summarize",
    "verify_run",
]
