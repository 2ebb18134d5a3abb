"""What the filter builds once and reuses every step: :class:`FilterSetup`.

The obstacles' boundary samples with their k-d tree and moments, the speed set, the world
limits, the robots' dynamics and the filter's knobs, the shrunk workspace box, and the
constants derived from them (sample radius, range margin, the thinnest resolvable
ellipsoid). Every pipeline stage (:mod:`.candidates`, :mod:`.tree`,
:mod:`.rows`, :mod:`.verify`) reads it; nothing mutates it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .. import kernels as K
from ..errors import InputError
from ..geometry import GEOM_TOL, Obstacles, as_points
from ..world.dynamics import Dynamics
from ..world.limits import WorldLimits, inner_box
from .params import ShieldParams
from .speed import SpeedSet

__all__ = ["FilterSetup"]


@dataclass(frozen=True)
class FilterSetup:
    """Static data of one filter (module docstring). Build it with :meth:`build`.

    :ivar samples: obstacle boundary samples (F, 2) at ``limits.spacing``.
    :ivar sample_tree: their k-d tree (None without obstacles).
    :ivar sample_mean, sample_cov: their mean (2,) and population covariance (2, 2) (the
        closed form of the mean LOS weight, ``shield.tree``).
    :ivar inner: (lo, hi) of the workspace shrunk by ``r_wall``, or None without workspace.
    :ivar delta_floor: thinnest ellipsoid for which no obstacle edge can pass between two
        samples unseen (``spacing < 2 w`` at the thinnest point a robot ``r_obs`` from an
        obstacle allows).
    :ivar dynamics: the robots' dynamics; unicycles (``projection_distance > 0``) get their
        rows on the bodies (``params.unicycle_rows``).
    :ivar kernel_*: the same data packed for the compiled kernels (:mod:`mlccst_env.kernels`):
        obstacle arrays, the samples' cell list, row / speed-set / check parameters.
    """

    obstacles: Obstacles
    limits: WorldLimits
    params: ShieldParams
    uses_los: bool
    speed: SpeedSet
    samples: np.ndarray
    sample_tree: cKDTree | None
    sample_mean: np.ndarray
    sample_cov: np.ndarray
    workspace: np.ndarray | None
    inner: tuple[np.ndarray, np.ndarray] | None
    delta_floor: float
    dynamics: Dynamics
    kernel_obstacles: tuple
    kernel_samples: tuple
    kernel_rows: np.ndarray
    kernel_speed: tuple
    kernel_verify: np.ndarray

    @classmethod
    def build(cls, obstacles: Obstacles, limits: WorldLimits, params: ShieldParams,
              uses_los: bool, workspace, dynamics: Dynamics) -> FilterSetup:
        samples = obstacles.sample_boundary(limits.spacing)
        samples.setflags(write=False)
        ws = None if workspace is None else as_points(workspace, "workspace", 2)
        if ws is not None and not np.all(ws[1] > ws[0]):
            raise InputError(f"workspace must be [[x0, y0], [x1, y1]] with x1 > x0 and y1 > y0, "
                             f"got {ws.tolist()}")
        lr = limits.r_obs / limits.r_comm
        speed = SpeedSet(limits.u_max, params.speed_limit, params.polygon_sides)
        return cls(
            obstacles=obstacles, limits=limits, params=params, uses_los=uses_los,
            speed=speed,
            samples=samples,
            sample_tree=cKDTree(samples) if len(samples) else None,
            sample_mean=samples.mean(0) if len(samples) else np.zeros(2),
            sample_cov=np.cov(samples.T, bias=True) if len(samples) > 1 else np.zeros((2, 2)),
            workspace=ws,
            inner=None if ws is None else inner_box(ws, limits.r_wall),
            delta_floor=float(0.5 * limits.spacing / np.sqrt(max(1 - (1 - 2 * lr) ** 2,
                                                                   1e-12))),
            dynamics=copy.copy(dynamics),  # its own: stepping it must not touch the world's
            kernel_obstacles=obstacles.kernel_arrays(),
            kernel_samples=K.sample_grid(samples),
            kernel_rows=K.row_params(limits.r_safe, limits.r_obs_samples, limits.r_comm,
                                     params.gamma, limits.u_max,
                                     limits.dt * limits.pair_speed**2, limits.r_wall, ws),
            kernel_speed=K.speed_args(speed),
            kernel_verify=K.verify_params(limits.r_safe, limits.r_obs, limits.r_wall,
                                          limits.r_comm, GEOM_TOL, ws),
        )

    @property
    def unicycle(self) -> bool:
        """The controlled points are not the bodies (rows go on the bodies)."""
        return self.dynamics.projection_distance > 0

    @property
    def inflate(self) -> bool:
        """Unicycle safety rows on the look-ahead points with grown radii."""
        return self.unicycle and self.params.unicycle_rows == "inflate"

    @property
    def range_margin(self) -> float:
        """Constant on the range rows, ``dt (2 u_max)^2``: bounds the dropped O(dt^2) term
        (bodies move at most ``dt u_max`` per step too)."""
        return float(self.kernel_rows[5])

    @property
    def has_samples(self) -> bool:
        return len(self.samples) > 0
