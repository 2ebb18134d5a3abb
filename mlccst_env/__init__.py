"""mlccst_env: multi-robot LOS connectivity environment and the MLCCST safety filter."""

__version__ = "0.1.0"

from . import los_coordination_v0
from .los_coordination_v0 import env, parallel_env
from .registration import register_envs

register_envs()

# shield / wrappers exports are added here by their owner (from .shield import ...).

__all__ = ["__version__", "env", "los_coordination_v0", "parallel_env"]
