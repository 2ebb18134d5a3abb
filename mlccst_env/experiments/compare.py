"""The paper's Fig. 3: one scenario and seed under several methods, :func:`run_compare`.

Writes ``OUT/<method>/`` (each a full rollout directory: ``metrics.csv``, ``summary.json``,
animation, snapshots), ``compare.png`` (four panels over time), ``compare.md`` (the summary
table in Markdown), ``compare.json`` (the same rows) and, when snapshots were asked for,
``snapshots.png`` (Fig. 1: one row of snapshots per method).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..shield.params import METHODS
from .config import RolloutConfig
from .records import markdown_table, write_json
from .rollout import RolloutResult, run_rollout

__all__ = ["COMPARE_COLUMNS", "CompareResult", "DEFAULT_METHODS", "run_compare", "summary_row"]

DEFAULT_METHODS = ("mlccst", "fixed", "mccst")

#: (summary key, Markdown header) of the comparison table
COMPARE_COLUMNS = (
    ("method", "method"),
    ("mean_filter_ms", "filter ms/step"),
    ("min_robot_distance", "min D robots [m]"),
    ("min_obstacle_distance", "min D obstacles [m]"),
    ("final_task_distance", "final D_ave [m]"),
    ("mean_task_distance", "mean D_ave [m]"),
    ("min_lambda2", "min λ2"),
    ("min_subgroup_lambda2", "min subgroup λ2"),
    ("disconnected_steps", "LOS-disconnected steps"),
    ("collision_steps", "collision steps"),
    ("mean_perturbation", "mean perturbation"),
    ("fallbacks", "fallbacks"),
)


@dataclass
class CompareResult:
    """What :func:`run_compare` returns: per-method rollouts, the table rows, files written."""

    results: dict[str, RolloutResult]
    table: list[dict]
    markdown: str
    paths: dict[str, Path] = field(default_factory=dict)


def summary_row(method: str, result: RolloutResult) -> dict:
    """One table row: ``method`` plus the aggregates named in :data:`COMPARE_COLUMNS`."""
    agg = result.summary["aggregates"]
    return {"method": method, **{k: agg.get(k) for k, _ in COMPARE_COLUMNS[1:]}}


def run_compare(config: RolloutConfig, methods: Sequence[str] = DEFAULT_METHODS,
                out_dir=None, policy=None, progress: bool = True) -> CompareResult:
    """Run ``config`` once per method (same scenario, N, seed) and compare.

    :param config: the rollout settings; its ``method`` is replaced by each of ``methods``.
    :param methods: shield methods, each at most once.
    :param out_dir: directory for the files listed in the module docstring (``None``: none).
    :param policy: nominal policy, as for :func:`~mlccst_env.experiments.run_rollout`.
    :param progress: show progress bars.
    """
    methods = list(methods)
    if not methods:
        raise ConfigError("compare needs at least one method")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ConfigError(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    if len(set(methods)) != len(methods):
        raise ConfigError(f"methods must be distinct, got {methods}")
    out = None if out_dir is None else Path(out_dir)
    results = {}
    for m in methods:
        results[m] = run_rollout(config.replace(method=m), policy=policy,
                                 out_dir=None if out is None else out / m, progress=progress)
    table = [summary_row(m, r) for m, r in results.items()]
    first = next(iter(results.values()))
    n, steps = first.summary["num_robots"], config.steps
    md = (f"Scenario `{config.scenario}`, N = {n}, {steps} steps, seed {config.seed}, "
          f"dynamics {config.dynamics}.\n\n" + markdown_table(table, COMPARE_COLUMNS))
    paths: dict[str, Path] = {}
    if out is not None:
        from .plots import compare_figure, snapshot_grid

        limits = first.summary["limits"]
        paths["figure"] = compare_figure({m: r.records for m, r in results.items()},
                                         out / "compare.png", limits["r_safe"], limits["r_obs"])
        (out / "compare.md").write_text(md)
        paths["markdown"] = out / "compare.md"
        paths["json"] = write_json(out / "compare.json", {
            "config": config.to_dict(), "methods": methods, "rows": table})
        if config.snapshots:
            imgs = {m: [(t, r.paths[f"snapshot_t{t:04d}"]) for t in config.snapshots]
                    for m, r in results.items()}
            paths["snapshots"] = snapshot_grid(imgs, out / "snapshots.png")
    return CompareResult(results, table, md, paths)
