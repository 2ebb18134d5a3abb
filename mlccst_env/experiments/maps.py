"""A gallery of generated maps: :func:`run_maps` (``mlccst maps``).

For every seed, the map ``random:SEED`` of :class:`~mlccst_env.scenarios.MapGenerator` is
drawn; the gallery ``maps.png`` shows each with its obstacles (black), start positions
(dots) and start boxes' area, task sites (crosses, circles dashed) and the task configuration
the team is sent to (``assign_targets(..., "holdable")``: hollow circles, its LOS links
grey), in the subgroup colours of the renderer. ``maps.json`` lists every map's seed, name,
obstacle count (a door wall is one obstacle) and polygon count, draws and redraw reasons;
with ``export=True`` each map is also written as ``random_SEED.toml``, a scenario file the
loader reads back identically. The gallery has a legend of these marks (:data:`LEGEND`).

The output directory keeps the contract of ``mlccst rollout``, ``compare`` and ``train``
(:mod:`.outputs`): a used ``--out`` is refused without ``overwrite``, the gallery is written
all or nothing with one run id (in ``maps.json`` and ``run.json``), and its manifest
``run.json`` lists every file of it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, require
from ..scenarios import MapGenerator, write_scenario
from ..scenarios.generate import GeneratedMap
from ..world.tasks import assign_targets, task_configuration
from .records import atomic_path, write_json
from .seeds import parse_seeds  # noqa: F401 - the gallery's name of the one seed parser

__all__ = ["LEGEND", "draw_map", "gallery_figure", "legend_handles", "parse_seeds", "run_maps"]


def draw_map(ax, gen_map: GeneratedMap) -> None:
    """Draw one generated map into the matplotlib axes ``ax`` (module docstring)."""
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle

    from ..envs.rendering import _color, draw_frame

    sc = gen_map.scenario
    draw_frame(ax, sc, 1.2)
    x = np.concatenate([g.positions for g in sc.subgroups])
    config = task_configuration(sc, assign_targets(sc, x, "holdable"))
    from ..geometry import _kernels

    edges = _kernels().team_figures(np.ascontiguousarray(config), sc.groups,
                                    sc.num_subgroups, sc.obstacles.kernel_arrays(),
                                    float(sc.limits.r_comm), True)[0]
    if len(edges):
        ax.add_collection(LineCollection(config[edges], colors=[(0.6, 0.6, 0.6)],
                                         linewidths=0.4, zorder=3))
    for g, sub in enumerate(sc.subgroups):
        c = _color(g)
        if sub.radius:
            ax.add_patch(Circle((float(sub.site[0]), float(sub.site[1])), sub.radius,
                                fill=False, ls="--", lw=0.8, ec=c,
                                zorder=1))
        ax.plot(*sub.site, marker="X", ms=6, color=c, mec="black", mew=0.5, zorder=5)
        mine = sc.groups == g
        ax.scatter(*x[mine].T, s=6, color=c, zorder=4)
        ax.scatter(*config[mine].T, s=10, facecolors="none", edgecolors=c, lw=0.6, zorder=4)
    ax.set_title(f"{sc.name}  ({gen_map.obstacles} obstacles, "
                 f"{gen_map.draws} draw{'s' if gen_map.draws > 1 else ''})", fontsize=7)


#: what the gallery's legend names, in its order (:func:`legend_handles`)
LEGEND = ("obstacle", "start", "task site", "circle task region", "task configuration",
          "its LOS links")


def legend_handles() -> list:
    """The legend of :func:`draw_map`'s marks (labels :data:`LEGEND`), in a neutral colour:
    the colour of a mark on a map is its subgroup's."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    grey = (0.35, 0.35, 0.35)
    return [Patch(facecolor="black", label=LEGEND[0]),
            Line2D([], [], ls="", marker="o", ms=3, color=grey, label=LEGEND[1]),
            Line2D([], [], ls="", marker="X", ms=6, color=grey, mec="black", mew=0.5,
                   label=LEGEND[2]),
            Line2D([], [], ls="--", lw=0.8, color=grey, label=LEGEND[3]),
            Line2D([], [], ls="", marker="o", ms=4, mfc="none", color=grey, mew=0.6,
                   label=LEGEND[4]),
            Line2D([], [], lw=0.8, color=(0.6, 0.6, 0.6), label=LEGEND[5])]


def gallery_figure(maps: list[GeneratedMap], columns: int = 4):
    """The gallery of ``maps`` (:func:`draw_map` each, ``columns`` per row) with the legend
    of its marks below them; a matplotlib figure (the caller closes it)."""
    plt = require("matplotlib.pyplot", "viz")
    cols = max(1, min(columns, len(maps)))
    rows = math.ceil(len(maps) / cols)
    lo, hi = maps[0].scenario.workspace
    w, h = hi - lo
    legend = 0.35  # inches below the maps
    height = 3.2 * h / w * rows + 0.3 * rows + legend
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, height), squeeze=False)
    for ax in axes.ravel()[len(maps):]:
        ax.axis("off")
    for ax, m in zip(axes.ravel(), maps, strict=False):
        draw_map(ax, m)
    fig.legend(handles=legend_handles(), loc="lower center", ncol=len(LEGEND), fontsize=7,
               frameon=False, title="colour: the subgroup", title_fontsize=7)
    fig.tight_layout(rect=(0.0, legend / height + 0.02, 1.0, 1.0))
    return fig


def run_maps(seeds: list[int], out_dir: str | Path, generator: MapGenerator | None = None,
             export: bool = False, columns: int = 4, progress: bool = True,
             overwrite: bool = False) -> dict[str, Any]:
    """Draw the maps of ``seeds`` into ``OUT/maps.png`` (+ ``maps.json``, and
    ``random_SEED.toml`` per map with ``export``); returns ``{"maps": [...], "paths":
    {...}, "run_id": ...}``.

    ``out_dir`` is a run directory like a rollout's (:mod:`.outputs`): one holding a run is
    refused unless ``overwrite``; the gallery is built in a hidden sibling and swapped in
    complete with its manifest ``run.json`` (every file with its size and hash), so an
    overwrite leaves no map file of the earlier gallery beside the new ones.
    """
    from tqdm.auto import tqdm

    from .. import validation as V
    from .outputs import Staging

    V.integer("", "columns", columns, low=1)
    seeds = [V.integer("", "seeds", s, low=0) for s in V.sequence("run_maps", "seeds", seeds)]
    if not seeds:
        raise ConfigError("run_maps needs at least one seed")
    if out_dir is None:
        raise ConfigError("run_maps writes a gallery: out_dir must name a directory")
    if generator is not None and not isinstance(generator, MapGenerator):
        raise ConfigError(f"generator must be a MapGenerator, got {type(generator).__name__}")
    require("matplotlib.pyplot", "viz")  # before anything is drawn or written
    gen = generator or MapGenerator()
    with Staging(out_dir, "maps", overwrite) as st:
        out = st.path
        maps = [gen.draw(s) for s in tqdm(seeds, desc="maps", unit="map",
                                          disable=not progress)]
        paths: dict[str, Path] = {}
        records = []
        for m in maps:
            rec = {"seed": m.seed, "name": m.scenario.name, "obstacles": m.obstacles,
                   "polygons": m.scenario.obstacles.num_polygons, "draws": m.draws,
                   "redraws": {k: v for k, v in m.redraws.items() if v}}
            if export:
                p = write_scenario(m.scenario, out / f"random_{m.seed}.toml",
                                   header=f"mlccst_env.scenarios.generate: map "
                                          f"{m.scenario.name}\n{_knobs(gen)}")
                rec["file"] = p.name
            records.append(rec)
        paths["json"] = write_json(out / "maps.json", {"run_id": st.run_id,
                                                       "generator": _knobs(gen),
                                                       "maps": records})
        fig = gallery_figure(maps, columns)
        paths["png"] = out / "maps.png"
        try:
            with atomic_path(paths["png"]) as tmp:
                fig.savefig(tmp, dpi=130, format="png")
        finally:
            import matplotlib.pyplot as plt

            plt.close(fig)
        st.commit()
    return {"maps": records, "paths": {k: st.final(p) for k, p in paths.items()},
            "run_id": st.run_id}


def _knobs(gen: MapGenerator) -> str:
    """The generator's knobs in one line (a TOML header, the JSON)."""
    return (f"num_robots={gen.num_robots} num_subgroups={gen.num_subgroups} "
            f"obstacles={list(gen.obstacles)} size={list(gen.size)} kinds={list(gen.kinds)}")
