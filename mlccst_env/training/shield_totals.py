"""The shield figures a training run counts, the same keys for every backend.

A run's ``train_summary.json`` has a ``shield`` block: team steps, how many of them the shield
corrected, fell back on, had a collision or an LOS disconnection, the status counts and the
largest applied speed (m/s). :func:`new_totals` starts one, :func:`merge_totals` adds another
into it (RLlib's env runners), :func:`summarize` adds the fractions per team step.
"""

from __future__ import annotations

from typing import Any

__all__ = ["FLAGS", "merge_totals", "new_totals", "summarize"]

#: the per-step flags counted in the totals (their fractions are ``<flag>_fraction``)
FLAGS = ("intervened", "fallbacks", "collisions", "disconnections")


def new_totals() -> dict[str, Any]:
    """Empty totals: every count 0, no status seen, ``max_applied_speed`` 0.0."""
    return {"steps": 0, **{k: 0 for k in FLAGS}, "status_counts": {},
            "max_applied_speed": 0.0}


def merge_totals(total: dict[str, Any], part: dict[str, Any]) -> dict[str, Any]:
    """Add the totals ``part`` into ``total`` (in place; returns it)."""
    for key, v in part.items():
        if key == "status_counts":
            for status, c in v.items():
                total[key][status] = total[key].get(status, 0) + c
        elif key == "max_applied_speed":
            total[key] = max(total[key], v)
        else:
            total[key] += v
    return total


def summarize(totals: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``totals`` with ``<flag>_fraction`` per team step for every :data:`FLAGS`
    entry (0.0 before the first step)."""
    s: dict[str, Any] = dict(totals, status_counts=dict(totals["status_counts"]))
    steps = max(int(totals["steps"]), 1)
    for key in FLAGS:
        s[f"{key}_fraction"] = int(totals[key]) / steps
    return s
