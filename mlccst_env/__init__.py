"""mlccst_env: multi-robot LOS connectivity environment and the MLCCST safety filter."""

__version__ = "0.1.0"

from . import los_coordination_v0
from .los_coordination_v0 import env, parallel_env
from .registration import register_envs

register_envs()

from .shield import MLCCSTFilter, ShieldParams, ShieldReport  # noqa: E402
from .wrappers import MLCCSTShield  # noqa: E402

__all__ = [
    "MLCCSTFilter",
    "MLCCSTShield",
    "ShieldParams",
    "ShieldReport",
    "__version__",
    "env",
    "los_coordination_v0",
    "parallel_env",
]
