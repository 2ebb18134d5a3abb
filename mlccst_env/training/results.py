"""What a training run produced, the same for both backends: :class:`TrainResult`, and the
summary's shield cross-check and package versions."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["TrainResult", "versions", "wrapper_stats", "write_run_files"]


@dataclass
class TrainResult:
    """What :func:`train` produced: the model, the summary dict and the written files."""

    model: object
    summary: dict
    files: dict = field(default_factory=dict)


def write_run_files(out: Path, config, summary: dict, files: dict, label: str) -> dict:
    """The files every backend's run directory gets beside its model: ``train_summary.json``,
    the ``checkpoints/`` and ``tb/`` entries and ``learning_curve.png`` (skipped without the
    viz extra: the run itself succeeded). Adds them to ``files`` and returns it."""
    from ..experiments.records import write_json
    from .policy import SUMMARY

    files["summary"] = write_json(out / SUMMARY, summary)
    if config.checkpoint_freq:
        files["checkpoints"] = out / "checkpoints"
    files["tensorboard"] = out / "tb"
    try:
        from .plotting import plot_learning_curves

        files["learning_curve"] = plot_learning_curves({label: summary},
                                                       out / "learning_curve.png")
    except ImportError:  # matplotlib is the viz extra
        pass
    return files


def wrapper_stats(vec) -> dict | None:
    """Summed ShieldStats of in-process copies (a cross-check of the callback's counts)."""
    shields = vec.shields()
    if shields is None:
        return None
    total: dict = {}
    for sh in shields:
        for key, v in sh.stats.as_dict().items():
            if isinstance(v, dict):
                d = total.setdefault(key, {})
                for s, c in v.items():
                    d[s] = d.get(s, 0) + c
            elif key not in ("intervened_fraction", "mean_filter_ms"):
                total[key] = total.get(key, 0) + v
    steps = max(total.get("steps", 0), 1)
    total["intervened_fraction"] = total.get("intervened", 0) / steps
    total["mean_filter_ms"] = 1e3 * total.get("time_total", 0.0) / steps
    return total


def versions() -> dict:
    import importlib.metadata as md

    out: dict[str, str | None] = {}
    for pkg in ("stable_baselines3", "torch", "supersuit", "pettingzoo", "gymnasium"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:  # pragma: no cover
            out[pkg] = None
    return out
