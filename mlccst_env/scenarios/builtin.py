"""Built-in scenarios: ``paper`` (the paper's Fig. 1), the constant-density ``scale`` family,
and the TOML files shipped in ``scenarios/data/`` (:data:`FILE_SCENARIOS`: ``narrow_doors`` -
staggered doors 0.14 m wide, ``concave`` - a U and an L), loadable by name.

Built-in ``paper`` scenario (the set-up of the paper's Fig. 1):

=============================  ===========================================================
quantity                       default
=============================  ===========================================================
workspace                      [-1.6, 1.6] x [-1.0, 1.0] m (Robotarium scale)
dt                             0.033 s
num_robots N                   40 (any N >= 4, one per subgroup; split as evenly as
                               possible, first groups get the remainder)
subgroups M                    4
subgroup 0                     biased rendezvous at site 1 = (0.30, 0.00)
subgroup 1                     circle formation, radius 0.25, around site 2 = (0.70, 0.60)
subgroup 2                     circle formation, radius 0.25, around site 3 = (0.70, -0.60)
subgroup 3                     circle formation, radius 0.25, around site 4 = (1.25, 0.00)
start regions (x in            subgroup 1: y in [0.45, 0.85]; subgroup 0: [0.02, 0.42];
[-1.45, -0.75])                subgroup 3: [-0.42, -0.02]; subgroup 2: [-0.85, -0.45]
obstacles (boxes)              door column x in [-0.35, -0.05]: y in [-1.0, -0.45],
                               [-0.2, 0.2], [0.45, 1.0] (two doors 0.25 m wide, centred at
                               y = +-0.325); one box x in [0.6, 0.9], y in [-0.2, 0.2]
                               between the sites
world limits                   :class:`~mlccst_env.world.WorldLimits` defaults (r_comm 0.5,
                               r_safe 0.04, r_obs 0.04, r_wall 0.02, u_max 0.2 m/s, ...)
start margins                  :mod:`mlccst_env.scenarios.sampling`
=============================  ===========================================================

The final configuration of ``paper`` can be LOS connected with r_comm = 0.5 (rendezvous
cluster - circles 2 and 3 - circle 4, around the right box), while subgroups heading for
different sites pass different doors, so straight edges between them cross the obstacles.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from ..geometry import Obstacles, box
from ..validation import is_int
from ..world.limits import WorldLimits
from .spec import Behavior, Scenario, Subgroup

__all__ = ["BUILTIN", "FILE_SCENARIOS", "list_scenarios", "paper_scenario", "scale_scenario",
           "scenario_file"]

BUILTIN = ("paper", "scale")
_DATA = Path(__file__).with_name("data")
#: scenario files shipped with the package, by name (``load_scenario("narrow_doors")``)
FILE_SCENARIOS = tuple(sorted(p.stem for p in _DATA.glob("*.toml")))


def scenario_file(name: str) -> Path:
    """Path of the shipped scenario file ``name`` (one of :data:`FILE_SCENARIOS`)."""
    return _DATA / f"{name}.toml"


def paper_scenario(num_robots: int | None = None, **limit_overrides) -> Scenario:
    """The paper's Fig. 1 set-up (module docstring table)."""
    limits = WorldLimits.from_dict({"dt": 0.033}, **limit_overrides)
    x0, x1 = -1.45, -0.75
    r = 0.25

    def sub(behavior: Behavior, site, radius: float | None, start) -> Subgroup:
        return Subgroup(behavior, np.array(site), 10, radius, None, np.array(start))

    subs = (
        sub(Behavior.RENDEZVOUS, (0.30, 0.00), None, [[x0, 0.02], [x1, 0.42]]),
        sub(Behavior.CIRCLE, (0.70, 0.60), r, [[x0, 0.45], [x1, 0.85]]),
        sub(Behavior.CIRCLE, (0.70, -0.60), r, [[x0, -0.85], [x1, -0.45]]),
        sub(Behavior.CIRCLE, (1.25, 0.00), r, [[x0, -0.42], [x1, -0.02]]),
    )
    obstacles = Obstacles.from_polygons([
        box((-0.35, -1.0), (-0.05, -0.45)),
        box((-0.35, -0.2), (-0.05, 0.2)),
        box((-0.35, 0.45), (-0.05, 1.0)),
        box((0.6, -0.2), (0.9, 0.2)),
    ])
    sc = Scenario("paper", np.array([[-1.6, -1.0], [1.6, 1.0]]), obstacles, subs, limits)
    return sc.with_num_robots(40 if num_robots is None else num_robots)


SCALE_SPACING = 0.3    # start grid spacing (m): 11.1 robots / m^2
SCALE_JITTER = 0.04    # uniform start jitter per coordinate (m), from reset(seed=...)
SCALE_BLOCK = 4        # one 0.12 m box obstacle per 4 x 4 grid cells (1.2 m x 1.2 m)


def scale_scenario(num_robots: int | None = None, **limit_overrides) -> Scenario:
    """The ``scale`` family: N robots at constant robot and obstacle density.

    The workspace is a square of side ``ceil(sqrt(N)) * 0.3 m``, robots start on a 0.3 m grid
    (jittered by +-0.04 m from the seeded generator) so the start is LOS connected, one
    0.12 m box sits in the middle of every 4 x 4 block of grid cells (between four robots,
    off every grid edge), and M = 4 subgroups are the four vertical strips of the grid:
    strip 0 does biased rendezvous to its strip's centre, strips 1-3 circle formation around
    theirs (radius a quarter of the strip width). Cost per robot is comparable across N
    (``benchmarks/bench_scale.py``). Default N = 256; any N >= 4 (one robot per subgroup).

    Strips are the columns ``c`` with ``4 c // side`` = strip; where that leaves a strip
    empty (N < 16 and N in 17-20, 26-30, 37-42: the filled columns are fewer than the side),
    the filled columns are split instead (``4 c // columns``), and with fewer than 4 filled
    columns (N <= 12) the grid is 4 columns wide, one per subgroup (a wider than tall box).
    Every N that had 4 non-empty strips keeps exactly its layout.
    """
    n = 256 if num_robots is None else num_robots
    if not (is_int(n) and n >= 4):
        raise ScenarioError(f"num_robots must be an int >= 4 for 'scale', got {n!r}")
    limits = WorldLimits.from_dict({"dt": 0.033}, **limit_overrides)
    side_n = int(math.ceil(math.sqrt(n)))
    h = SCALE_SPACING
    rows_n = side_n
    cols = np.arange(n) // side_n  # fill column by column
    rows = np.arange(n) % side_n
    strip = np.minimum(cols * 4 // side_n, 3)
    if len(np.unique(strip)) < 4:  # too few filled columns for the side: split those
        filled = int(cols.max()) + 1
        if filled >= 4:
            strip = cols * 4 // filled
        else:  # 4 columns, one subgroup each, as even as possible
            counts = [n // 4 + (1 if k < n % 4 else 0) for k in range(4)]
            cols = np.repeat(np.arange(4), counts)
            rows = np.concatenate([np.arange(c) for c in counts])
            strip, rows_n = cols, max(counts)
    width = max(side_n, int(cols.max()) + 1) * h
    x = np.stack([(cols + 0.5) * h, (rows + 0.5) * h], axis=1)
    # one box per 4 x 4 cells, centred on a grid-cell corner between four robots
    side_x = int(round(width / h))
    centres = [((i + 2) * h, (j + 2) * h) for i in range(0, side_x - 3, SCALE_BLOCK)
               for j in range(0, rows_n - 3, SCALE_BLOCK)]
    boxes = [box((cx - 0.06, cy - 0.06), (cx + 0.06, cy + 0.06)) for cx, cy in centres]
    subs = []
    for g in range(4):
        members = x[strip == g]
        if len(members) == 0:
            raise ScenarioError(f"num_robots={n} is too small to fill 4 strips")
        lo, hi = members.min(0), members.max(0)
        site = 0.5 * (lo + hi)
        beh = Behavior.RENDEZVOUS if g == 0 else Behavior.CIRCLE
        radius = None if g == 0 else max(0.25 * (hi[0] - lo[0] + h), 0.2)
        subs.append(Subgroup(beh, site, len(members), radius, members))
    return Scenario("scale", np.array([[0.0, 0.0], [width, rows_n * h]]),
                    Obstacles.from_polygons(boxes), tuple(subs), limits, jitter=SCALE_JITTER)


def list_scenarios() -> tuple[str, ...]:
    """Names of the built-in scenarios (code and shipped files)."""
    return BUILTIN + FILE_SCENARIOS
