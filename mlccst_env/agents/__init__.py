"""Nominal policies (team-level ``team_action(world)`` and SB3-style ``predict``):

- :mod:`.scripted` - the task policies (:class:`TaskPolicy`: rendezvous and circle formation),
  :class:`ZeroPolicy`, :class:`RandomPolicy`;
- :mod:`.escape` - :class:`EscapePolicy`, the task policy with an escape from the shield's
  deadlocks;
- :mod:`.stress` - adversarial commands for testing a safety filter.
"""

from .base import Policy
from .escape import EscapePolicy
from .scripted import RandomPolicy, TaskPolicy, ZeroPolicy, saturate
from .stress import RandomHeadingPolicy, ScatterPolicy, TowardObstaclesPolicy

__all__ = ["EscapePolicy", "Policy", "RandomHeadingPolicy", "RandomPolicy", "ScatterPolicy",
           "TaskPolicy", "TowardObstaclesPolicy", "ZeroPolicy", "saturate"]
