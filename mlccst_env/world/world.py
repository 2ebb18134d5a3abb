"""The simulated workspace: a pure numpy state holder (no spaces, agents dicts or rendering).

:class:`World` holds positions (N, 2) (the controlled points, see :mod:`mlccst_env.dynamics`),
headings (N,), subgroup labels, per-robot task targets, the obstacles and the workspace.

Workspace bounds: after the dynamics step, positions are projected (clipped componentwise)
onto the workspace box shrunk by ``r_wall``. The shield adds wall rows, so a shielded robot
never reaches the clip; an unfiltered one slides along the border. Obstacles are not enforced
by the world: without a filter robots may drive through them (``connectivity()`` reports the
exact distance, 0 inside).

The LOS edges and the connectivity figures come from one compiled call per state
(:func:`mlccst_env.kernels.team_figures`), the waypoints from another; both are cached until
the next :meth:`World.step`. What depends only on the scenario (boundary samples, roadmap) is
built once per scenario (:mod:`.scene`), the roadmap's cost-to-go once per episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from .. import metrics
from ..errors import InputError, ScenarioError
from ..geometry import _kernels, as_points
from .dynamics import Dynamics, make_dynamics
from .navigation import Roadmap
from .scene import Scene, scene
from .tasks import assign_targets

if TYPE_CHECKING:  # pragma: no cover
    from ..scenarios import Scenario

__all__ = ["Connectivity", "World"]


@dataclass(frozen=True)
class Connectivity:
    """Connectivity and safety figures of one state (plain Python types, exactly comparable).

    :param connected: global LOS graph connected.
    :param lambda2: its algebraic connectivity (0.0 exactly when disconnected).
    :param subgroup_connected: per-subgroup flags (M,).
    :param subgroup_lambda2: per-subgroup lambda_2 (M,).
    :param min_robot_distance: smallest robot-robot distance (m).
    :param min_obstacle_distance: smallest exact robot-obstacle distance (m), 0 inside.
    :param num_edges: number of LOS edges.
    """

    connected: bool
    lambda2: float
    subgroup_connected: tuple[bool, ...]
    subgroup_lambda2: tuple[float, ...]
    min_robot_distance: float
    min_obstacle_distance: float
    num_edges: int


class World:
    """State of the robot team in a scenario.

    :param scenario: the :class:`~mlccst_env.scenarios.Scenario` (``limits`` are its
        :class:`~mlccst_env.world.WorldLimits`).
    :param positions: (N, 2) controlled points.
    :param headings: (N,) headings (rad); zeros when ``None``.
    :param dynamics: a :class:`~mlccst_env.world.Dynamics` or its name.
    :param check: refuse a state whose bodies already break a safety limit (robots closer than
        r_safe, within r_obs of an obstacle, outside the shrunk workspace) with a
        :class:`~mlccst_env.errors.ScenarioError` naming the robots.
    :param slots: circle slot layout, ``"holdable"`` (default) or ``"even"``
        (:func:`~mlccst_env.world.assign_targets`).
    """

    def __init__(self, scenario: Scenario, positions, headings=None,
                 dynamics: str | Dynamics = "single_integrator", check: bool = True,
                 slots: str = "holdable"):
        n = scenario.num_robots
        self.scenario = scenario
        self.limits = scenario.limits
        self.positions = as_points(positions, "positions", n).copy()
        if headings is not None and np.size(headings) != n:
            raise InputError(f"headings must have shape ({n},), got {np.shape(headings)}")
        self.headings = (np.zeros(n) if headings is None
                         else np.asarray(headings, dtype=float).reshape(n).copy())
        self.groups = np.array(scenario.groups, dtype=np.int64)  # its own copy
        self.obstacles = scenario.obstacles
        self.workspace = scenario.workspace
        self.dt = scenario.dt
        self.dynamics = make_dynamics(dynamics)
        if not np.all(np.isfinite(self.headings)):
            raise InputError("headings has a non-finite entry")
        self.targets = assign_targets(scenario, self.positions, slots)
        self.steps = 0
        self._lo, self._hi = scenario.inner_workspace
        self._scene: Scene = scene(scenario)
        self._waypoint_table: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._cache: dict = {}
        #: per robot, the obstacle edge that blocked its way to each roadmap node and to its
        #: target at the last observation (tried first next time: the same waypoints)
        self._hints: np.ndarray | None = None
        #: the lambda_2 figures of the last observed graph, kept while its edges stay
        #: (kernels.kept_lambdas: the same figures, computed once per graph)
        self._lambdas: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        #: compute lambda_2 (:meth:`connectivity`'s ``lambda2``, ``subgroup_lambda2``); False:
        #: they are NaN and the eigenvalue problems are skipped (an env's ``info_level``)
        self.with_lambda2 = True
        if check:
            why = scenario.check_positions(self.bodies, strict=False,
                                           robots=np.arange(n))
            if why:
                raise ScenarioError(f"invalid state of the robots' bodies: {why}")

    @classmethod
    def from_scenario(cls, scenario: Scenario, rng: np.random.Generator,
                      dynamics: str | Dynamics = "single_integrator",
                      slots: str = "holdable") -> World:
        """A valid start: the *bodies* from ``scenario.sample_positions(rng)`` (collision-free
        with margins, LOS connected globally and per subgroup), headings uniform from rng, and
        the controlled points where the dynamics puts them (the bodies themselves for the single
        integrator)."""
        bodies = scenario.sample_positions(rng)
        th = rng.uniform(-np.pi, np.pi, size=scenario.num_robots)
        dyn = make_dynamics(dynamics)
        return cls(scenario, dyn.controlled_points(bodies, th), th, dyn, check=False,
                   slots=slots)

    @property
    def num_robots(self) -> int:
        return len(self.positions)

    @property
    def obstacle_samples(self) -> np.ndarray:
        """Obstacle boundary samples (F, 2) at ``limits.spacing`` (read-only, built once per
        scenario)."""
        return self._scene.samples

    @property
    def sample_tree(self) -> cKDTree:
        """k-d tree over :attr:`obstacle_samples` (built once per scenario)."""
        return self._scene.sample_tree

    @property
    def sample_grid(self) -> tuple:
        """Cell list of :attr:`obstacle_samples` for the compiled searches."""
        return self._scene.sample_grid

    @property
    def roadmap(self) -> Roadmap:
        """The navigation roadmap (built once per scenario)."""
        return self._scene.roadmap

    @property
    def bodies(self) -> np.ndarray:
        """Body centres (N, 2) (the positions for the single integrator; cached)."""
        return self._cached("bodies", lambda: self.dynamics.body_centers(self.positions,
                                                                         self.headings))

    def step(self, u, checked: bool = False) -> None:
        """Apply controls ``u`` (N, 2) for one period ``dt``, then clip the bodies to the
        workspace shrunk by ``r_wall``. ``checked=True``: the caller has validated ``u``
        (float64, finite, (N, 2)), as the env's action conversion does."""
        if not checked:
            u = as_points(u, "u", self.num_robots)
        x, th = self.dynamics.step(self.positions, self.headings, u, self.dt)
        dyn = self.dynamics
        bodies = np.minimum(np.maximum(dyn.body_centers(x, th), self._lo), self._hi)  # clip
        self.positions = dyn.controlled_points(bodies, th)
        self.headings = th
        self.steps += 1
        self._cache = {}

    def _cached(self, key, fn):
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    def los_edges(self) -> np.ndarray:
        """LOS edges (E, 2) between the bodies (cached until the next step)."""
        return self._figures()[0]

    def waypoints(self) -> np.ndarray:
        """Next navigation waypoint (N, 2) toward each robot's target (see navigation)."""
        return self._cached("wp", self._waypoints)

    def _table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(targets, column of each in the cost table, cost-to-go (V, T)) for the waypoints:
        once per episode (the targets are fixed), not once per step; a new targets array
        (assigned, not edited in place) gets a new table."""
        table = self._waypoint_table
        if table is None or table[0] is not self.targets:
            targets = self.targets = np.ascontiguousarray(self.targets, dtype=np.float64)
            table = self._waypoint_table = (targets, *self.roadmap.target_table(targets))
        return table

    def _waypoints(self) -> np.ndarray:
        targets, tidx, cost = self._table()
        return self.roadmap.waypoints(self.positions, targets, (tidx, cost))

    def observe(self, neighbours: int, points: int) -> np.ndarray:
        """Observations (N, 6 + M + 5 ``neighbours`` + 3 ``points``) float32
        (:mod:`mlccst_env.envs.observation`), computed in one compiled call together with
        the LOS graph, the connectivity figures, the waypoints and the target distances,
        which are cached for this state (:func:`mlccst_env.kernels.team_step`)."""
        rm = self.roadmap
        table = self._table()
        shape = (len(self.positions), len(rm.nodes) + 1)
        if self._hints is None or self._hints.shape != shape:
            self._hints = np.full(shape, -1, dtype=np.int64)
        if self._lambdas is None:
            self._lambdas = _kernels().lambda_cache(1, shape[0], self.scenario.num_subgroups)
        fig = _kernels().team_step(
            self.bodies, self.positions, table[0], self.groups, self.scenario.num_subgroups,
            self.obstacles.kernel_arrays(), self.limits.r_comm, table[1], rm.nodes, table[2],
            rm.clearance, self.sample_grid, neighbours, points, np.bool_(self.with_lambda2),
            self._hints, *self._lambdas, np.int64(0))
        cache = self._cache
        cache["fig"], cache["wp"], cache["dist"] = fig[:7], fig[7], fig[9]
        return fig[8]

    def _figures(self) -> tuple:
        """The compiled team figures of the bodies (:func:`mlccst_env.kernels.team_figures`)."""
        fig = self._cache.get("fig")
        if fig is None:
            fig = self._cache["fig"] = _kernels().team_figures(
                self.bodies, self.groups, self.scenario.num_subgroups,
                self.obstacles.kernel_arrays(), self.limits.r_comm, bool(self.with_lambda2))
        return fig

    def connectivity(self) -> Connectivity:
        """Connectivity and safety figures of the bodies (cached until the next step)."""
        c = self._cache.get("conn")
        if c is None:
            edges, connected, lam, flags, sub_lam, min_robot, min_obs = self._figures()
            if not self.with_lambda2:
                lam, sub_lam = math.nan, np.full(len(sub_lam), math.nan)
            c = self._cache["conn"] = Connectivity(
                connected=connected, lambda2=lam, subgroup_connected=tuple(flags.tolist()),
                subgroup_lambda2=tuple(sub_lam.tolist()), min_robot_distance=min_robot,
                min_obstacle_distance=min_obs, num_edges=len(edges))
        return c

    def target_distances(self) -> np.ndarray:
        """Distance (N,) of each robot to its own target (site or circle slot; cached until
        the next step)."""
        d = self._cache.get("dist")
        if d is None:
            d = self._cache["dist"] = np.linalg.norm(self.positions - self.targets, axis=1)
        return d

    def task_distances(self) -> np.ndarray:
        """Distance (N,) of each robot to its subgroup's task region (the site, or the
        circle itself: :func:`metrics.task_distances`; cached until the next step)."""
        d = self._cache.get("task")
        if d is None:  # metrics.task_distances, compiled (the env reads it every step)
            sites, radii = self._scene.task_regions
            d = self._cache["task"] = _kernels().task_distances(self.positions, self.groups,
                                                                sites, radii)
        return d

    def mean_task_distance(self) -> float:
        """The team's mean task distance D_ave (:meth:`task_distances`' mean, numpy's bits;
        cached until the next step): what the progress clock and the escape controller's
        stall history follow."""
        m = self._cache.get("d_ave")
        if m is None:
            d = self.task_distances()
            m = self._cache["d_ave"] = float(d.sum()) / len(d)  # = d.mean(), without its overhead
        return m

    def region_distances(self, regions: tuple) -> np.ndarray:
        """Distance (N,) of each robot to its success region in ``regions``
        (:func:`~mlccst_env.world.success.success_regions` of the scenario:
        :func:`~mlccst_env.world.success.region_distances`, compiled; cached until the next
        step)."""
        c = self._cache.get("region")
        if c is None or c[0] is not regions:
            m = self.scenario.num_subgroups
            if len(regions) != 3 or any(len(a) != m for a in regions):
                raise InputError(f"regions must be success_regions(scenario): sites, radii "
                                 f"and discs of the {m} subgroups")
            c = self._cache["region"] = (regions, _kernels().region_distances(
                self.positions, self.groups, *regions))
        return c[1]

    def task_distance(self, per_subgroup: bool = False):
        """Average distance to the task region (see :func:`metrics.task_distance`)."""
        return metrics.task_distance(self.positions, self.scenario, per_subgroup,
                                     distances=self.task_distances())

    def copy(self) -> World:
        w = World(self.scenario, self.positions, self.headings, self.dynamics, check=False,
                  slots="even")  # the targets are copied below
        w.targets = self.targets.copy()
        w.steps = self.steps
        w._waypoint_table = self._waypoint_table
        return w
