"""A gallery of generated maps: :func:`run_maps` (``mlccst maps``).

For every seed, the map ``random:SEED`` of :class:`~mlccst_env.scenarios.MapGenerator` is
drawn; the gallery ``maps.png`` shows each with its obstacles (black), start positions
(dots) and start boxes' area, task sites (crosses, circles dashed) and the task configuration
the team is sent to (``assign_targets(..., "holdable")``: hollow circles, its LOS links
grey), in the subgroup colours of the renderer. ``maps.json`` lists every map's seed, name,
obstacle count (a door wall is one obstacle) and polygon count, draws and redraw reasons;
with ``export=True`` each map is also written as ``random_SEED.toml``, a scenario file the
loader reads back identically.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import require
from ..scenarios import MapGenerator, write_scenario
from ..scenarios.generate import GeneratedMap
from ..world.tasks import assign_targets, task_configuration
from .seeds import parse_seeds  # noqa: F401 - the gallery's name of the one seed parser

__all__ = ["draw_map", "parse_seeds", "run_maps"]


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


def run_maps(seeds: list[int], out_dir: str | Path, generator: MapGenerator | None = None,
             export: bool = False, columns: int = 4, progress: bool = True) -> dict[str, Any]:
    """Draw the maps of ``seeds`` into ``OUT/maps.png`` (+ ``maps.json``, and
    ``random_SEED.toml`` per map with ``export``); returns ``{"maps": [...], "paths":
    {...}}``."""
    from tqdm.auto import tqdm

    gen = generator or MapGenerator()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    maps = [gen.draw(s) for s in tqdm(seeds, desc="maps", unit="map", disable=not progress)]
    paths: dict[str, Path] = {}
    records = []
    for m in maps:
        rec = {"seed": m.seed, "name": m.scenario.name, "obstacles": m.obstacles,
               "polygons": m.scenario.obstacles.num_polygons, "draws": m.draws,
               "redraws": {k: v for k, v in m.redraws.items() if v}}
        if export:
            p = write_scenario(m.scenario, out / f"random_{m.seed}.toml",
                               header=f"mlccst_env.scenarios.generate: map {m.scenario.name}\n"
                                      f"{_knobs(gen)}")
            rec["file"] = p.name
        records.append(rec)
    (out / "maps.json").write_text(json.dumps({"generator": _knobs(gen), "maps": records},
                                              indent=2), encoding="utf-8")
    paths["json"] = out / "maps.json"
    plt = require("matplotlib.pyplot", "viz")
    cols = max(1, min(columns, len(maps)))
    rows = math.ceil(len(maps) / cols)
    w, h = gen.size
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * cols * h / w * rows / cols
                                                  + 0.3 * rows), squeeze=False)
    for ax in axes.ravel()[len(maps):]:
        ax.axis("off")
    for ax, m in zip(axes.ravel(), maps, strict=False):
        draw_map(ax, m)
    fig.tight_layout()
    fig.savefig(out / "maps.png", dpi=130)
    plt.close(fig)
    paths["png"] = out / "maps.png"
    return {"maps": records, "paths": paths}


def _knobs(gen: MapGenerator) -> str:
    """The generator's knobs in one line (a TOML header, the JSON)."""
    return (f"num_robots={gen.num_robots} num_subgroups={gen.num_subgroups} "
            f"obstacles={list(gen.obstacles)} size={list(gen.size)} kinds={list(gen.kinds)}")
