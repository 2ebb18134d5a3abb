"""Learning-curve figure of one or more training runs (matplotlib, imported lazily)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import require

__all__ = ["plot_learning_curves"]


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if len(y) < window or window < 2:
        return y
    kernel = np.ones(window) / window
    head = np.array([y[: i + 1].mean() for i in range(window - 1)])
    return np.concatenate([head, np.convolve(y, kernel, mode="valid")])


def plot_learning_curves(summaries: dict, path: str | Path, reference: dict | None = None,
                         window: int = 10) -> Path:
    """Episode return (robots' mean) against timesteps, one line per run.

    :param summaries: ``{label: train_summary dict}``.
    :param path: PNG to write.
    :param reference: optional ``{label: value}`` horizontal lines (e.g. the scripted policy's
        return on the same episode length).
    :param window: moving-average window in episodes (raw returns drawn faint).
    """
    require("matplotlib", "viz")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    for k, (label, s) in enumerate(summaries.items()):
        ep = s.get("episodes", [])
        if not ep:
            continue
        t = np.array([e["timesteps"] for e in ep], dtype=float)
        r = np.array([e["return"] for e in ep], dtype=float)
        color = f"C{k}"
        ax.plot(t, r, color=color, alpha=0.2, lw=0.8)
        ax.plot(t, _smooth(r, window), color=color, lw=1.8, label=label)
    for k, (label, v) in enumerate((reference or {}).items()):
        ax.axhline(v, color="0.3", ls=("--", ":", "-.")[k % 3], lw=1.2, label=label)
    ax.set_xlabel("timesteps (robot-steps)")
    ax.set_ylabel("episode return per robot")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # a run too short to finish an episode has none
        ax.legend(loc="lower right", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no episode finished yet", transform=ax.transAxes, ha="center")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
