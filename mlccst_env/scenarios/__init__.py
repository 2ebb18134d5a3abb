"""Scenarios: workspace, obstacles, subgroups with their tasks, limits and seeded starts.

- :mod:`.spec` - :class:`Behavior`, :class:`Subgroup`, :class:`Scenario` (frozen);
- :mod:`.sampling` - valid start states from a seeded generator;
- :mod:`.builtin` - ``paper`` (the paper's Fig. 1, table in its docstring) and ``scale``;
- :mod:`.loader` - TOML files (docs/design.md, "Scenario files"), :func:`load_scenario` and
  :func:`scenario_source` (a scenario, or a generator for a new map per episode);
- :mod:`.generate` - :func:`generate`, the seeded map generator (:class:`MapGenerator`, its
  knobs validated in :mod:`.knobs`), with :mod:`.layout` (its pipeline), :mod:`.shapes` (its
  obstacles) and :mod:`.freespace` (its free-space check);
- :mod:`.export` - a scenario as a TOML file the loader reads back identically.
"""

from ..world.tasks import assign_targets
from .builtin import BUILTIN, list_scenarios, paper_scenario, scale_scenario
from .export import scenario_to_dict, scenario_to_toml, write_scenario
from .generate import GeneratedMap, MapGenerator, generate
from .loader import load_scenario, scenario_from_dict, scenario_source
from .spec import Behavior, Scenario, Subgroup

__all__ = [
    "BUILTIN",
    "Behavior",
    "GeneratedMap",
    "MapGenerator",
    "Scenario",
    "Subgroup",
    "assign_targets",
    "generate",
    "list_scenarios",
    "load_scenario",
    "paper_scenario",
    "scale_scenario",
    "scenario_from_dict",
    "scenario_source",
    "scenario_to_dict",
    "scenario_to_toml",
    "write_scenario",
]
