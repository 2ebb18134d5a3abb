"""Nominal policies (team-level ``team_action(world)`` and SB3-style ``predict``):

- :mod:`.scripted` - the task policies (:class:`TaskPolicy`: rendezvous and circle formation),
  :class:`ZeroPolicy`, :class:`RandomPolicy`;
- :mod:`.stress` - adversarial commands for testing a safety filter.
"""

from .base import Policy
from .scripted import RandomPolicy, TaskPolicy, ZeroPolicy, saturate
from .stress import RandomHeadingPolicy, ScatterPolicy, TowardObstaclesPolicy

__all__ = ["Policy", "RandomHeadingPolicy", "RandomPolicy", "ScatterPolicy", "TaskPolicy",
           "TowardObstaclesPolicy", "ZeroPolicy", "saturate"]
