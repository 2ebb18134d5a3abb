"""Rendering in the style of the paper's Fig. 1 (matplotlib, imported lazily: extra ``viz``).

Black obstacles, robots coloured by subgroup (blue, red, green, magenta, then matplotlib's
cycle), task sites as crosses in the subgroup colour (with the dashed target circle for circle
formation), LOS edges thin grey, enforced edges (set by the shield) bold pure red, and a step
counter. :class:`Renderer` builds the figure once and only updates the artists' data, so a
frame costs one ``canvas.draw()`` (tens of milliseconds for 40 robots).
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, cast

import numpy as np

from ..errors import require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.backends.backend_agg import FigureCanvasAgg

__all__ = ["Renderer", "render_frame", "SUBGROUP_COLORS", "ENFORCED_COLOR"]

SUBGROUP_COLORS = ("#1f4fd8", "#d62728", "#2ca02c", "#d000d0", "#ff7f0e", "#17becf",
                   "#8c564b", "#7f7f7f")
ENFORCED_COLOR = (1.0, 0.0, 0.0)
LOS_COLOR = (0.6, 0.6, 0.6)


def _color(g: int) -> str:
    return SUBGROUP_COLORS[g % len(SUBGROUP_COLORS)]


def draw_frame(ax, scenario, lw: float) -> None:
    """The workspace box (line width ``lw``) and the obstacles of ``scenario`` in the axes
    ``ax``, with limits, equal aspect and no ticks: what every picture of a map starts from."""
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Rectangle

    ws = scenario.workspace
    ax.set_xlim(ws[0, 0], ws[1, 0])
    ax.set_ylim(ws[0, 1], ws[1, 1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.add_patch(Rectangle(ws[0], *(ws[1] - ws[0]), fill=False, lw=lw, ec="black"))
    ax.add_collection(PolyCollection(scenario.obstacles.polygons(), facecolors="black",
                                     edgecolors="black", zorder=2))


class Renderer:
    """A reusable figure for one scenario.

    :param scenario: the scenario (workspace, obstacles, sites).
    :param width, height: frame size in pixels.
    :param human: draw into a pyplot window when the backend is interactive; headless
        (non-interactive backend) it renders off-screen and shows nothing.
    """

    def __init__(self, scenario, width: int = 640, height: int = 420, human: bool = False):
        mpl = require("matplotlib", "viz")
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle

        dpi = 100
        self.human = False
        if human:
            plt = require("matplotlib.pyplot", "viz")
            backend = mpl.get_backend()
            self.human = backend.lower() not in ("agg", "pdf", "svg", "ps", "cairo",
                                                 "template")
            if not self.human:  # no display: say so once, rather than show nothing silently
                warnings.warn(f"render_mode='human': matplotlib's backend {backend!r} cannot "
                              f"open a window (no display?); frames are drawn off-screen and "
                              f"not shown. Use render_mode='rgb_array' to get them, or set an "
                              f"interactive backend (MPLBACKEND)", RuntimeWarning, stacklevel=3)
            self.fig = (plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi) if self.human
                        else Figure(figsize=(width / dpi, height / dpi), dpi=dpi))
        else:
            self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        if not self.human:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            FigureCanvasAgg(self.fig)
        self.scenario = scenario
        ax = self.fig.add_axes((0.02, 0.02, 0.96, 0.96))
        draw_frame(ax, scenario, 1.5)
        for g, sub in enumerate(scenario.subgroups):
            if sub.radius:
                ax.add_patch(Circle(sub.site, sub.radius, fill=False, ls="--", lw=1.0,
                                    ec=_color(g), zorder=1))
            ax.plot(*sub.site, marker="X", ms=10, color=_color(g), mec="black", zorder=5)
        self.los = LineCollection([], colors=[LOS_COLOR], linewidths=0.6, zorder=3)
        self.enforced = LineCollection([], colors=[ENFORCED_COLOR], linewidths=2.5, zorder=4)
        # unicycles: a short line from each body to its controlled (look-ahead) point
        self.heading = LineCollection([], colors=["black"], linewidths=1.0, zorder=6)
        ax.add_collection(self.los)
        ax.add_collection(self.enforced)
        ax.add_collection(self.heading)
        colors = [_color(int(g)) for g in scenario.groups]
        self.robots = ax.scatter(np.zeros(scenario.num_robots), np.zeros(scenario.num_robots),
                                 s=28, c=colors, edgecolors="black", linewidths=0.5, zorder=6)
        self.text = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", ha="left",
                            fontsize=10, zorder=7)
        self.ax = ax

    def update(self, world, enforced_edges=None, step: int | None = None) -> None:
        """Move the artists to ``world``'s state (robots drawn at their bodies)."""
        x = world.bodies
        e = world.los_edges()
        if world.dynamics.projection_distance > 0:
            self.heading.set_segments(np.stack([x, world.positions], axis=1))  # type: ignore[arg-type]
        segs: np.ndarray | list = np.stack([x[e[:, 0]], x[e[:, 1]]], axis=1) if len(e) else []
        # matplotlib's stubs want a Sequence; it documents and takes an (S, 2, 2) array
        self.los.set_segments(segs)  # type: ignore[arg-type]
        if enforced_edges is not None and len(enforced_edges):
            f = np.asarray(enforced_edges, dtype=np.int64).reshape(-1, 2)
            f = f[(f >= 0).all(axis=1)]
            segs = np.stack([x[f[:, 0]], x[f[:, 1]]], axis=1)
            self.enforced.set_segments(segs)  # type: ignore[arg-type]
        else:
            self.enforced.set_segments([])
        self.robots.set_offsets(x)
        self.text.set_text(f"t = {world.steps if step is None else step}")

    def frame(self, world, enforced_edges=None, step: int | None = None) -> np.ndarray:
        """RGB frame (H, W, 3) uint8 of ``world``."""
        self.update(world, enforced_edges, step)
        self.fig.canvas.draw()
        canvas = cast("FigureCanvasAgg", self.fig.canvas)  # Agg, or an Agg-based window
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def show(self, world, enforced_edges=None, step: int | None = None, fps: float = 30) -> None:
        """Human mode: update the window (no-op display when headless)."""
        self.update(world, enforced_edges, step)
        if self.human:
            plt = require("matplotlib.pyplot", "viz")
            self.fig.canvas.draw_idle()
            plt.pause(1.0 / fps)
        else:
            self.fig.canvas.draw()

    def close(self) -> None:
        if self.human:
            plt = require("matplotlib.pyplot", "viz")
            plt.close(self.fig)


def render_frame(world, scenario=None, enforced_edges=None, step: int | None = None,
                 width: int = 640, height: int = 420) -> np.ndarray:
    """One-shot RGB frame (H, W, 3) uint8; use :class:`Renderer` for many frames."""
    r = Renderer(scenario if scenario is not None else world.scenario, width, height)
    return r.frame(world, enforced_edges, step)
