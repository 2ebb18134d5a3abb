"""The paper's Fig. 3: one scenario and seed under several methods, :func:`run_compare`.

Writes ``OUT/<method>/`` (each a full rollout directory: ``metrics.csv``, ``summary.json``,
animation, snapshots), ``compare.png`` (four panels over time), ``compare.md`` (the summary
table in Markdown), ``compare.json`` (the same rows) and, when snapshots were asked for,
``snapshots.png`` (Fig. 1: one row of snapshots per method), and ``run.json``. The whole
directory is one run (one run id in every ``summary.json``, ``metrics.csv`` and
``compare.json``), built in a staging sibling and swapped in complete (:mod:`.outputs`), so an
overwrite never leaves stale method folders. Without the ``viz`` extra the GIFs and
``compare.png`` are skipped (:attr:`CompareResult.skipped`); ``snapshots`` then is an error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..shield.params import METHODS
from .config import RolloutConfig
from .media import Skipped, optional, plan_media
from .outputs import Staging, new_run_id
from .records import markdown_table, write_json, write_text
from .rollout import RolloutResult, simulate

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
    skipped: list[Skipped] = field(default_factory=list)
    run_id: str = ""


def summary_row(method: str, result: RolloutResult) -> dict:
    """One table row: ``method`` plus the aggregates named in :data:`COMPARE_COLUMNS`."""
    agg = result.summary["aggregates"]
    return {"method": method, **{k: agg.get(k) for k, _ in COMPARE_COLUMNS[1:]}}


def run_compare(config: RolloutConfig, methods: Sequence[str] = DEFAULT_METHODS,
                out_dir=None, policy=None, progress: bool = True,
                overwrite: bool = False) -> CompareResult:
    """Run ``config`` once per method (same scenario, N, seed) and compare.

    :param config: the rollout settings; its ``method`` is replaced by each of ``methods``.
    :param methods: shield methods, each at most once.
    :param out_dir: directory for the files listed in the module docstring (``None``: none).
    :param policy: nominal policy, as for :func:`~mlccst_env.experiments.run_rollout`.
    :param progress: show progress bars.
    :param overwrite: replace a run already in ``out_dir`` (else refused, see
        :mod:`.outputs`).
    """
    methods = [methods] if isinstance(methods, str) else list(methods)  # one by name
    if not methods:
        raise ConfigError("compare needs at least one method")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ConfigError(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    if len(set(methods)) != len(methods):
        raise ConfigError(f"methods must be distinct, got {methods}")
    if out_dir is None:
        return _compare(config, methods, None, new_run_id(), policy, progress, False, [])
    animation, skipped = plan_media(config)
    with Staging(out_dir, "compare", overwrite) as st:
        res = _compare(config, methods, st.path, st.run_id, policy, progress, animation,
                       skipped)
        st.commit()
    res.paths = {k: st.final(p) for k, p in res.paths.items()}
    for r in res.results.values():
        r.paths = {k: st.final(p) for k, p in r.paths.items()}
    return res


def _compare(config, methods, out: Path | None, run_id: str, policy, progress, animation,
             skipped) -> CompareResult:
    results = {}
    for m in methods:
        results[m] = simulate(config.replace(method=m), policy,
                              None if out is None else out / m, run_id, animation, progress,
                              [Skipped(f"{m}/{s.file}", s.extra, s.reason) for s in skipped])
    table = [summary_row(m, r) for m, r in results.items()]
    first = next(iter(results.values()))
    n, steps = first.summary["num_robots"], config.steps
    md = (f"Scenario `{config.scenario}`, N = {n}, {steps} steps, seed {config.seed}, "
          f"dynamics {config.dynamics}.\n\n" + markdown_table(table, COMPARE_COLUMNS))
    paths: dict[str, Path] = {}
    skipped = [s for r in results.values() for s in r.skipped]
    if out is not None:
        from .plots import compare_figure, snapshot_grid

        limits = first.summary["limits"]
        fig, skip = optional("compare.png", "viz", compare_figure,
                             {m: r.records for m, r in results.items()}, out / "compare.png",
                             limits["r_safe"], limits["r_obs"])
        if fig is not None:
            paths["figure"] = fig
        else:
            skipped.append(skip)
        paths["markdown"] = write_text(out / "compare.md", md)
        paths["json"] = write_json(out / "compare.json", {
            "run_id": run_id, "config": config.to_dict(), "methods": methods, "rows": table,
            "skipped": [s.file for s in skipped]})
        if config.snapshots:
            imgs = {m: [(t, r.paths[f"snapshot_t{t:04d}"]) for t in config.snapshots]
                    for m, r in results.items()}
            paths["snapshots"] = snapshot_grid(imgs, out / "snapshots.png")
    return CompareResult(results, table, md, paths, skipped, run_id)
