"""The MLCCST safety filter: pure numerics, usable without the environment.

>>> from mlccst_env.shield import MLCCSTFilter, ShieldParams
>>> filt = MLCCSTFilter(obstacles, groups, ShieldParams(r_comm=0.5), method="mlccst")
>>> u, report = filt(x, u_hat)          # x, u_hat: (N, 2) arrays

Modules: ``params`` (ShieldParams), ``ellipsoid`` (Q and h_los), ``barriers`` (rows and
pruning), ``tree`` (weights, subgroup-first spanning tree), ``qp`` (qpsolvers), ``filter``.
"""

from .filter import MLCCSTFilter, ShieldReport
from .params import METHODS, ShieldParams

__all__ = ["METHODS", "MLCCSTFilter", "ShieldParams", "ShieldReport"]
