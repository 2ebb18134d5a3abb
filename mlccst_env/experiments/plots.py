"""Figures of the paper's Result section (matplotlib, extra ``viz``, off-screen Agg canvas).

- :func:`compare_figure` - Fig. 3: four panels over time, one line per method.
- :func:`scale_figure` - Fig. 4: five panels over team size, mean with std error bars.
- :func:`snapshot_grid` - Fig. 1: rows of snapshot PNGs (one row per method).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import require
from .records import atomic_path

__all__ = ["METHOD_COLORS", "compare_figure", "scale_figure", "snapshot_grid"]

METHOD_COLORS = {"mlccst": "#d62728", "fixed": "#2ca02c", "mccst": "#1f4fd8", "none": "#7f7f7f"}
METHOD_LABELS = {"mlccst": "MLCCST", "fixed": "Fixed MLCCST", "mccst": "MCCST", "none": "none"}


def _figure(width: float, height: float):
    require("matplotlib", "viz")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _label(m: str) -> str:
    return METHOD_LABELS.get(m, m)


def _color(m: str, k: int) -> str:
    return METHOD_COLORS.get(m, f"C{k}")


def compare_figure(records: Mapping[str, Sequence[dict]], path: str | Path, r_safe: float,
                   r_obs: float, dpi: int = 110) -> Path:
    """Fig. 3: D_min (robots solid, obstacles dashed), D_ave, lambda_2 (global solid, min
    subgroup dashed), average control perturbation, over the steps, one colour per method."""
    fig = _figure(16, 3.6)
    axes = fig.subplots(1, 4)
    for k, (m, rows) in enumerate(records.items()):
        t = np.array([r["step"] for r in rows])
        c = _color(m, k)

        def col(key, rows=rows):
            return np.array([r[key] for r in rows], dtype=float)

        axes[0].plot(t, col("min_robot_distance"), color=c, lw=1.2, label=f"{_label(m)} robots")
        axes[0].plot(t, col("min_obstacle_distance"), color=c, lw=1.2, ls="--",
                     label=f"{_label(m)} obstacles")
        axes[1].plot(t, col("task_distance"), color=c, lw=1.4, label=_label(m))
        axes[2].plot(t, col("lambda2"), color=c, lw=1.2, label=f"{_label(m)} global")
        axes[2].plot(t, col("min_subgroup_lambda2"), color=c, lw=1.0, ls="--",
                     label=f"{_label(m)} min subgroup")
        axes[3].plot(t, col("perturbation"), color=c, lw=1.0, label=_label(m))
    axes[0].axhline(r_safe, color="black", lw=0.8, ls=":", label=f"r_safe = {r_safe:g} m")
    if abs(r_obs - r_safe) > 1e-12:
        axes[0].axhline(r_obs, color="black", lw=0.8, ls="-.", label=f"r_obs = {r_obs:g} m")
    axes[0].set_yscale("log")
    axes[2].set_yscale("symlog", linthresh=0.1)  # lambda_2 = 0 (disconnected) stays visible
    axes[3].set_yscale("symlog", linthresh=1e-5)
    titles = ("(a) $D_{min}$ to robots / obstacles [m]", "(b) $D_{ave}$ to task region [m]",
              "(c) algebraic LOS connectivity $\\lambda_2$",
              "(d) avg control perturbation [m$^2$/s$^2$]")
    return _finish(fig, axes, titles, "time step", 7, path, dpi)


def _finish(fig, axes, titles, xlabel: str, legend_size: int, path, dpi: int) -> Path:
    """Title, label, grid and legend every panel, then save the figure to ``path``."""
    for ax, title in zip(axes, titles, strict=True):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=legend_size)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    return path


#: (row key, panel title) of the scale figure; D_min shows robots and obstacles
SCALE_PANELS = (
    ("mean_filter_ms", "(a) filter time per step [ms]"),
    ("min_robot_distance", "(b) $D_{min}$ robots (solid) / obstacles (dashed) [m]"),
    ("final_task_distance", "(c) final $D_{ave}$ to task region [m]"),
    ("mean_lambda2", "(d) time-mean algebraic LOS connectivity $\\lambda_2$"),
    ("mean_perturbation", "(e) avg control perturbation [m$^2$/s$^2$]"),
)


def scale_figure(stats: Sequence[dict], path: str | Path, r_safe: float | None = None,
                 dpi: int = 110) -> Path:
    """Fig. 4 from :func:`mlccst_env.experiments.scale.aggregate` rows (mean +- std)."""
    fig = _figure(20, 3.8)
    axes = fig.subplots(1, 5)
    methods = list(dict.fromkeys(s["method"] for s in stats))
    for k, m in enumerate(methods):
        rows = sorted((s for s in stats if s["method"] == m), key=lambda s: s["size"])
        x = np.array([s["size"] for s in rows], dtype=float)
        c = _color(m, k)
        for ax, (key, _) in zip(axes, SCALE_PANELS, strict=True):
            mean = np.array([s[f"{key}_mean"] for s in rows], dtype=float)
            std = np.array([s[f"{key}_std"] for s in rows], dtype=float)
            ax.errorbar(x, mean, yerr=std, color=c, marker="o", ms=4, capsize=3, lw=1.3,
                        label=_label(m))
            if key == "min_robot_distance":
                mo = np.array([s["min_obstacle_distance_mean"] for s in rows], dtype=float)
                so = np.array([s["min_obstacle_distance_std"] for s in rows], dtype=float)
                ax.errorbar(x, mo, yerr=so, color=c, marker="s", ms=3, capsize=3, lw=1.0,
                            ls="--")
    if r_safe is not None:
        axes[1].axhline(r_safe, color="black", lw=0.8, ls=":", label=f"r_safe = {r_safe:g} m")
    return _finish(fig, axes, [t for _, t in SCALE_PANELS], "team size N", 8, path, dpi)


def snapshot_grid(images: Mapping[str, Sequence[tuple[int, str | Path]]], path: str | Path,
                  dpi: int = 100) -> Path:
    """Fig. 1: one row per method of ``(step, png_path)`` snapshots with captions."""
    require("matplotlib", "viz")
    from matplotlib.image import imread

    rows = [(m, list(snaps)) for m, snaps in images.items() if snaps]
    ncol = max(len(s) for _, s in rows)
    first = imread(rows[0][1][0][1])
    h, w = first.shape[:2]
    fig = _figure(ncol * w / 100, len(rows) * (h / 100 + 0.35))
    axes = np.atleast_2d(fig.subplots(len(rows), ncol, squeeze=False))
    for i, (m, snaps) in enumerate(rows):
        for j in range(ncol):
            ax = axes[i, j]
            ax.axis("off")
            if j < len(snaps):
                t, p = snaps[j]
                ax.imshow(imread(p))
                ax.set_title(f"t = {t} ({_label(m)})", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    return path
