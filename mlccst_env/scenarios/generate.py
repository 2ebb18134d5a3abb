"""Seeded workspace generator: :func:`generate` (one map) and :class:`MapGenerator` (its knobs).

``generate(seed, ...)`` returns a :class:`~mlccst_env.scenarios.Scenario` named
``"random:SEED"``, the same for the same seed and knobs in every process (one
``numpy.random.default_rng(seed)`` drives every draw); ``seed=None`` is a fresh map, its
seed drawn from the OS's entropy and kept in the name. A map is drawn in this order, and a
draw that fails a check is redrawn from the same generator (so deterministically), the
reason counted in :attr:`GeneratedMap.redraws`:

1. **obstacles** (``obstacles``): each of a count drawn in the range is a ``kinds`` shape
   (:mod:`.shapes`: boxes, rotated boxes, convex polygons, L and U walls, door walls) placed
   uniformly, at least ``gap`` from every other obstacle and from the border (door walls span
   the workspace: they touch the border and their doors are the only gaps), up to 30 tries
   each (``obstacle_placement``);
2. **free space** connected at ``clearance`` on an occupancy grid (:mod:`.freespace`), one
   component (``free_space``);
3. **task regions**: subgroup sites in free space with margins - a circle's whole curve at
   least 2 r_obs + 2 cm from every obstacle and inside the shrunk workspace, a rendezvous
   site as far from them as its packed cluster reaches plus that margin - each next one a
   uniform gap of 3 r_safe ... 0.6 r_comm from an earlier one, regions disjoint by 3 r_safe
   (``sites``);
4. **start area**: a block of one box per subgroup (a grid of ``ceil(sqrt(M))`` columns, each
   box the smallest that holds twice its robots at the start sampler's spacing, at least
   0.16 m), obstacle-free with a 2 r_obs + 1 cm margin, away from the task regions and biased
   away from them (``start_area``);
5. **starts** drawn by the scenarios' own start sampler (:func:`.sampling.sample_start`:
   margins 2 r_safe, 2 r_obs, r_wall; LOS connected globally and per subgroup), up to 10
   draws (``start``);
6. **task configuration** as :func:`~mlccst_env.world.assign_targets` lays it out from those
   starts (``slots="holdable"``): LOS connected globally and within every subgroup with links
   at most (1 - SLOT_SLACK) r_comm (:func:`~mlccst_env.world.tasks.task_configuration_score`
   = 1; ``not_holdable``), every point of it in the shrunk workspace and at least 2 r_obs from
   every obstacle (the slots ``assign_targets`` accepts) and r_safe from the others
   (``task_configuration``).

Steps 3-6 are tried 4 times on one obstacle layout before the layout is redrawn;
``max_draws`` layouts, then :class:`~mlccst_env.errors.ScenarioError` names the reasons
(knobs that leave too little room). The starts are stored as explicit positions, so the
loader checks them again when the map is read back from TOML (:func:`.export.scenario_to_toml`).

The code is split by job: :mod:`.knobs` (:class:`MapGenerator`: the knobs below, validated),
:mod:`.layout` (the pipeline above, :class:`GeneratedMap`), :mod:`.shapes` and
:mod:`.freespace` (its obstacles and free-space check), and this module the entry points
(:func:`generate`, :func:`parse_random`), where every name is importable from as before.

Knobs (:class:`MapGenerator`; a range is ``(lo, hi)`` or one number):

==================  ======================  ==================================================
knob                default                 range / meaning
==================  ======================  ==================================================
``num_robots``      40                      ``num_subgroups`` ... 1000; split as evenly as
                                            possible, first subgroups get the remainder
``num_subgroups``   4                       1 ... 16
``behaviors``       ``None``                subgroup 0 rendezvous, the others circle (the
                                            paper's; the same for every map, so the
                                            observation's subgroup one-hot tells it);
                                            ``"random"``: drawn per map; or M names
``obstacles``       ``None``                count range 0 ... 64 (a door wall is one
                                            obstacle, though it is 2 or 3 polygons);
                                            ``None``: about one per 2 m^2 to one per m^2
                                            (3 ... 6 at the default size)
``size``            (3.2, 2.0)              workspace width, height (m), each 1 ... 100,
                                            centred on the origin (the paper's)
``kinds``           all of :data:`KINDS`    which shapes to draw from (uniformly)
``obstacle_size``   (0.2, 0.6)              extent of a free-standing shape (m), 0.05 ...
                                            half the smaller side (the default's top is
                                            capped there too)
``thickness``       (0.06, 0.15)            L / U / door wall thickness (m), 0.02 ... 0.5
``door_width``      (0.18, 0.3)             door width (m), 2 clearance + 2 cells ... 1
``gap``             0.2                     least obstacle-obstacle and obstacle-border
                                            distance (m), 2 clearance + 2 cells ... 1
``radius``          (0.15, 0.3)             circle radius (m), 0.05 ... a quarter of the
                                            smaller side (the default's top is capped
                                            there); raised where the even slots of a
                                            subgroup would be closer than 3 r_safe, and
                                            lowered where neighbouring ones would be
                                            farther than 0.9 of a holdable link
``clearance``       ``None`` (1.5 r_obs)    free-space clearance (m), r_obs ... 0.5
``limits``          ``WorldLimits()``       the maps' world limits
``max_draws``       100                     obstacle layouts before giving up, 1 ... 10000
==================  ======================  ==================================================
"""

from __future__ import annotations

from typing import Any

from ..errors import ScenarioError
from ..world.limits import WorldLimits
from .knobs import MapGenerator
from .layout import GRID_CELL, REASONS, GeneratedMap
from .shapes import KINDS
from .spec import Scenario

__all__ = ["GRID_CELL", "KINDS", "REASONS", "GeneratedMap", "MapGenerator", "generate",
           "parse_random"]


def generate(seed: int | None, num_robots: int = 40, num_subgroups: int = 4,
             behaviors: Any = None, obstacles: Any = None, size: Any = (3.2, 2.0),
             **knobs) -> Scenario:
    """The generated map of ``seed`` (module docstring; ``knobs``: the other fields of
    :class:`MapGenerator`, ``limits`` a :class:`~mlccst_env.world.WorldLimits` or a dict;
    an unknown knob is a :class:`~mlccst_env.errors.ConfigError` naming it). ``seed=None``
    draws a fresh map whose seed S (from the OS's entropy) is in its name ``"random:S"``,
    so ``generate(S)`` draws it again (:meth:`MapGenerator.draw`)."""
    if isinstance(knobs.get("limits"), dict):
        knobs["limits"] = WorldLimits.from_dict(knobs["limits"])
    return MapGenerator(num_robots, num_subgroups, behaviors, obstacles, size,
                        **knobs).generate(seed)


def parse_random(spec: Any) -> tuple[bool, int | None]:
    """``"random"`` -> (True, None) (a new map per episode); ``"random:S"`` -> (True, S) (map
    S); anything else -> (False, None). A bad seed is a :class:`ScenarioError`."""
    if not isinstance(spec, str) or not (spec == "random" or spec.startswith("random:")):
        return False, None
    if spec == "random":
        return True, None
    text = spec[len("random:"):]
    if not text.isdigit():
        raise ScenarioError(f"scenario {spec!r}: 'random:SEED' needs an integer seed >= 0, "
                            f"got {text!r}")
    return True, int(text)
