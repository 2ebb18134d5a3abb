"""Scenarios: workspace, obstacles, subgroups with their tasks, limits and seeded starts.

- :mod:`.spec` - :class:`Behavior`, :class:`Subgroup`, :class:`Scenario` (frozen);
- :mod:`.sampling` - valid start states from a seeded generator;
- :mod:`.builtin` - ``paper`` (the paper's Fig. 1, table in its docstring) and ``scale``;
- :mod:`.loader` - TOML files (docs/design.md, "Scenario files") and :func:`load_scenario`.
"""

from ..world.tasks import assign_targets
from .builtin import BUILTIN, list_scenarios, paper_scenario, scale_scenario
from .loader import load_scenario, scenario_from_dict
from .spec import Behavior, Scenario, Subgroup

__all__ = [
    "BUILTIN",
    "Behavior",
    "Scenario",
    "Subgroup",
    "assign_targets",
    "list_scenarios",
    "load_scenario",
    "paper_scenario",
    "scale_scenario",
    "scenario_from_dict",
]
