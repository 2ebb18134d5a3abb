"""The MLCCST safety filter: pure numerics, usable without the environment.

>>> from mlccst_env.shield import MLCCSTFilter, ShieldParams
>>> from mlccst_env.world import WorldLimits
>>> filt = MLCCSTFilter(obstacles, groups, limits=WorldLimits(r_comm=0.5), method="mlccst")
>>> u, report = filt(x, u_hat)          # x, u_hat: (N, 2) arrays

The pipeline, one module per stage: ``candidates`` -> ``tree`` -> ``rows`` (built by
``barriers``, with ``ellipsoid`` and the ``speed`` set) -> ``qp`` -> ``verify`` -> ``report``;
``filter`` orchestrates them over a ``setup`` built once; ``params`` holds the knobs.
Importing this package loads numpy, scipy and the QP solvers only (no RL framework).
"""

from ..world.limits import WorldLimits
from .filter import MLCCSTFilter
from .params import METHODS, ShieldParams, split_params
from .report import FALLBACK_STATUSES, STATUSES, ShieldReport

__all__ = ["FALLBACK_STATUSES", "METHODS", "MLCCSTFilter", "STATUSES", "ShieldParams",
           "ShieldReport", "WorldLimits", "split_params"]
