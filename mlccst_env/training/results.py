"""What a training run produced, the same for both backends: :class:`TrainResult`, and the
summary's shield cross-check and package versions."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["TrainResult", "versions", "wrapper_stats"]


@dataclass
class TrainResult:
    """What :func:`train` produced: the model, the summary dict and the written files."""

    model: object
    summary: dict
    files: dict = field(default_factory=dict)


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
