"""The simulated world: limits, dynamics, tasks, navigation and the :class:`World` state.

- :mod:`.limits` - :class:`WorldLimits` (r_comm, r_safe, r_obs, r_wall, u_max, dt, spacing),
  :func:`inner_box`, :func:`saturate`;
- :mod:`.dynamics` - single integrator and unicycle (:data:`DYNAMICS` names);
- :mod:`.tasks` - :class:`Behavior` and per-robot task targets;
- :mod:`.navigation` - the visibility roadmap behind the scripted policies' waypoints;
- :mod:`.world` - :class:`World` (positions, headings, cached LOS graph and figures).
"""

from .dynamics import DYNAMICS, Dynamics, SingleIntegrator, Unicycle, make_dynamics
from .limits import LIMIT_NAMES, WorldLimits, inner_box, saturate
from .tasks import Behavior, assign_targets
from .world import Connectivity, World

__all__ = [
    "DYNAMICS",
    "LIMIT_NAMES",
    "Behavior",
    "Connectivity",
    "Dynamics",
    "SingleIntegrator",
    "Unicycle",
    "World",
    "WorldLimits",
    "assign_targets",
    "inner_box",
    "make_dynamics",
    "saturate",
]
