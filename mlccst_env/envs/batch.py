"""B copies of the env advanced by one compiled call: :class:`BatchAdvance`.

The batched TorchRL env holds B PettingZoo envs (:class:`~.los_coordination.LOSCoordinationEnv`,
shielded or not). :meth:`BatchAdvance.advance` does their ``advance`` (the world's step, the
observation, reward, truncation and the batched env's info rows) for all of them in one call of
:func:`mlccst_env.kernels.env_batch`, on state arrays with a leading copy axis that it keeps:
positions (and unicycles' headings), the reward's last distances, step counters, episode
lengths, targets and their waypoint tables. The arrays are the copies' state; each copy's env is
brought up to date from them only when something reads or steps it by itself (:meth:`sync`: its
world's positions and step, its last observation and distances, the end of its episode), so the
kernel's steps cost no Python per copy. Whoever reads a copy syncs it first: the batched env
before a reset, before a copy the filter sends to its Python path and when a user takes
``env.copies``. The nominal controllers' state (the escape controller's stall history and
kept slots, the progress clock; what the scripted block, the holds and the escape trigger
read) is arrays too, planned in one compiled call after the advance
(:class:`~.batch_nominal.BatchNominal`); where those arrays do not reproduce the controller
(a user's own policy class) a copy whose next step reads its env's Python state is synced
after every step instead. Then it sees the state it would have without this class;
:meth:`load` takes a copy's state back into the arrays after such a Python step or a reset.

It applies where the kernel reproduces the env exactly (:meth:`supports`): either body (single
integrator or unicycle; any action mode: the caller maps the actions to commands), an
observation of the kernel's blocks with at most the held-edge, correction, ``time_left``,
``in_region``, ``progress_clock`` and ``scripted`` blocks, no team-scope team reward, no human
rendering. The progress clock and the escape controller's scripted block are the nominal
controllers' (above; without their arrays each copy fills them after the kernel,
:func:`.episode.fill_caller_blocks`), the rest of the step compiled. Every active copy is
advanced in the one call, on one map or on maps of their own (a new generated map per
episode, ``scenario="random"``): the kernel takes the maps' constants
stacked on a map axis (:class:`_MapStack`; a copy's row is rebuilt when its scenario object
changes, :meth:`applies`). Copies whose state shows a collision get their per-robot cost from
the exact collided set in Python.
"""

from __future__ import annotations

import numpy as np

from .. import kernels as K
from ..geometry import GEOM_TOL
from ..kernels.map_stack import OBSTACLE_LAYOUT, SAMPLE_GRID_LAYOUT, MapStack, copy_rows
from ..metrics import collided_robots
from ..world.dynamics import SingleIntegrator, Unicycle, make_dynamics
from ..world.tasks import Behavior
from .batch_nominal import BatchNominal
from .episode import fill_caller_blocks

__all__ = ["BatchAdvance", "behind_copies"]


def behind_copies(behind: np.ndarray, k: int | None) -> list[int]:
    """The copies a ``sync(k)`` writes: copy k if it is ``behind`` (every copy behind: None)."""
    if k is None:
        return np.flatnonzero(behind).tolist()
    return [k] if behind[k] else []

_ROW = {key: r for r, key in enumerate(K.env_step.INFO_ROWS)}


def _supports(base) -> bool:
    lay = base.obs_layout
    return (type(_dynamics(base)) in (SingleIntegrator, Unicycle)  # the kernel's two models
            and base.render_mode != "human"
            and not (lay.own_neighbours or lay.other_neighbours)
            and not (base.team_reward and base.team_reward_scope == "team"))


def _caller_scripted(base) -> bool:
    """The scripted block is filled in Python after the kernel (the escape controller's)."""
    return bool(base.obs_layout.scripted and base.nominal != "task")


class BatchAdvance:
    """The compiled advance of B env copies (module docstring): one kernel call for copies on
    one map, one per copy on maps of their own; build it with :meth:`build` (None where it
    does not apply).

    :ivar obs: the last observations (B, N, D) float32.
    :ivar info: the last info rows (:data:`mlccst_env.kernels.env_step.INFO_ROWS`, B, N)
        float32.
    :ivar waypoints: the copies' next waypoints (B, N, 2) after the last advance.
    """

    def states(self) -> np.ndarray:
        """Every copy's ``env.state()`` (B, 6N) float32 from the arrays: positions, vectors to
        the targets, vectors to the waypoints (of the last advance or load)."""
        b, x = self.b, self.x
        return np.concatenate([x.reshape(b, -1), (self.targets - x).reshape(b, -1),
                               (self.waypoints - x).reshape(b, -1)], axis=1).astype(np.float32)

    def __init__(self, envs: list, penalties: list[tuple[float, float]] | None = None,
                 lambda2: bool = True):
        self.lambda2 = bool(lambda2)
        self.envs = envs
        ref = envs[0]
        b, n = len(envs), len(ref.possible_agents)
        self.b, self.n = b, n
        self.x = np.zeros((b, n, 2))
        #: the copies' headings (B, N) (unicycles; zeros for the single integrator)
        self.th = np.zeros((b, n))
        #: the unicycles' model (None: single integrators)
        self.unicycle = _unicycle(ref)
        self.prev = np.zeros((b, n))
        self.steps = np.zeros(b, dtype=np.int64)
        self.max_cycles = np.zeros(b, dtype=np.int64)
        self.targets = np.zeros((b, n, 2))
        self.tidx = np.zeros((b, n), dtype=np.int64)
        self.obs = np.zeros((b, n, ref.obs_layout.dim), dtype=np.float32)
        self.rew = np.zeros((b, n))
        self.trunc = np.zeros(b, dtype=bool)
        self.info = np.zeros((len(K.env_step.INFO_ROWS), b, n), dtype=np.float32)
        self.collided = np.zeros(b, dtype=bool)
        self.waypoints = np.zeros((b, n, 2))
        #: the lambda_2 figures of each copy's last graph (the kernel keeps them while the
        #: edges stay): edges, their count (-1: none), the team's and each subgroup's
        m = ref.scenario.num_subgroups
        self.lam_edges, self.lam_count, self.lam_vals = K.lambda_cache(b, n, m)
        #: each copy's waypoint hints (kernels.waypoints_hinted), sized with the map stack
        self.hints = np.full((b, n, 1), -1, dtype=np.int64)
        self._no_tree = np.full((b, max(n - 1, 0), 2), -1, dtype=np.int64)
        self._no_counts = np.zeros(b, dtype=np.int64)
        self._zeros = np.zeros((b, n))
        self._no_corrected = np.zeros((b, n), dtype=bool)
        self._penalties = (penalties or [(0.0, 0.0)])[0]
        self._seen = [e.scenario for e in envs]
        self._valid = True
        #: the blocks each copy fills in Python after the kernel (scripted, progress clock)
        self._caller = (_caller_scripted(ref), bool(ref.obs_layout.progress_clock))
        #: each copy's env is synced after every step: its next step reads its Python state
        self._eager = any(self._caller) or bool(ref.actions_through_nominal)
        #: the copies' nominal controllers on arrays (where the Python state is theirs)
        self.nominal = BatchNominal.build(self) if self._eager else None
        self._eager = self._eager and self.nominal is None
        #: the copies whose env is behind the arrays (stepped by the kernel, not synced)
        self.behind = np.zeros(b, dtype=bool)
        #: how many batched advances ran (a count for tests and profiles)
        self.calls = 0
        #: the kernel's map constants: one map for every copy, or one per copy
        self._maps: MapStack | None = None
        self._mi = np.zeros(b, dtype=np.int64)  # the map row of each copy
        #: the kernel's switches, every copy's (the same settings)
        self._ip = _switches(ref, self.lambda2)
        #: the copies' cost-to-go tables (B, V, T) for their waypoints (V: the stack's)
        self.ctg = np.zeros((b, 0, max(n, 1)))
        self._use_maps(list(range(b)))

    @property
    def per_copy(self) -> bool:
        """Whether the copies play maps of their own (a map row per copy)."""
        return self._maps is not None and self._maps.count > 1

    @staticmethod
    def supports(base) -> bool:
        """Whether the kernel reproduces this env's advance (module docstring)."""
        return _supports(base)

    @classmethod
    def build(cls, envs: list, penalties: list[tuple[float, float]] | None = None,
              lambda2: bool = True) -> BatchAdvance | None:
        """The compiled advance of ``envs`` (PettingZoo envs, unwrapped), or None unless
        every copy is supported and they have the same settings (their maps may differ).
        ``penalties``: each copy's shield penalties (correction, intervention);
        ``lambda2=False``: the lambda_2 info rows are not computed (0.0)."""
        if not envs or not all(_supports(e) for e in envs):
            return None
        if not all(_same_settings(envs[0], e) for e in envs):
            return None
        pens = penalties or [(0.0, 0.0)] * len(envs)
        if len(set(pens)) != 1:
            return None
        return cls(envs, pens, lambda2)

    def applies(self) -> bool:
        """Whether the kernel still steps the copies (the same settings), checked again only
        when a copy's scenario object changed (a copy of ``scenario="random"`` draws a new
        map at reset); the map constants of the copies that moved are rebuilt then."""
        envs = self.envs
        if all(e.scenario is s for e, s in zip(envs, self._seen, strict=True)):
            return self._valid
        changed = [k for k, (e, s) in enumerate(zip(envs, self._seen, strict=True))
                   if e.scenario is not s]
        self._seen = [e.scenario for e in envs]
        was_valid = self._valid
        self._valid = all(_same_settings(envs[0], e) for e in envs)
        if self._valid:  # after a spell it did not apply, every copy's map is rebuilt
            self._use_maps(changed if was_valid else list(range(self.b)))
        return self._valid

    def _use_maps(self, changed: list[int]) -> None:
        """The map constants after the copies ``changed`` moved to another map: one row
        when every copy plays the same map, else one per copy."""
        envs, b = self.envs, self.b
        shared = all(_same_scenario(envs[0].scenario, e.scenario) for e in envs[1:])
        self._maps, self._mi, changed = copy_rows(
            self._maps, _LAYOUT, lambda k: _map(envs[k], self._penalties), b, shared, changed)
        v = self._maps.capacity("nodes")
        if self.ctg.shape[1] != v:  # the stack's node capacity changed: every copy reloads
            self.ctg = np.full((b, v, self.ctg.shape[2]), np.inf)
            self.hints = np.full((b, self.n, v + 1), -1, dtype=np.int64)
            if self.nominal is not None:
                self.nominal.resize(v)
            changed = list(range(b))
        for k in changed:
            self.load(k)

    def sync(self, k: int | None = None) -> None:
        """Bring copy k's env (every copy's: None) up to date with the arrays, if behind."""
        for j in behind_copies(self.behind, k):
            env = self.envs[j]
            w = env.world
            w.positions = self.x[j].copy()
            w.headings = self.th[j].copy()
            w.steps = int(self.steps[j])
            w._cache = {"wp": self.waypoints[j].copy()}
            env._prev = self.prev[j].copy()
            env._obs = self.obs[j]
            if self.trunc[j]:
                env.agents = []
            if self.nominal is not None:
                self.nominal.sync(j)
            self.behind[j] = False

    def check_can_step(self) -> None:
        """Every copy's ``env.check_can_step()``, from the arrays for the copies behind."""
        for k in np.flatnonzero(~self.behind).tolist():
            self.envs[k].check_can_step()
        over = np.flatnonzero(self.behind & self.trunc)
        if len(over):
            from ..errors import InputError

            raise InputError(f"copy {int(over[0])}: the episode is over (truncated); "
                             f"call reset()")

    def load(self, k: int) -> None:
        """Take copy k's state (after a reset or a step in Python) into the arrays."""
        self.sync(k)  # a copy behind reads its state from the arrays: the same
        self.lam_count[k] = -1  # another state (or map): its graph's figures are not kept
        self.hints[k] = -1
        env = self.envs[k]
        w = env.world
        if w is None:
            return
        self.x[k] = w.positions
        self.th[k] = w.headings
        self.steps[k] = w.steps
        self.max_cycles[k] = env.max_cycles
        self.prev[k] = env._prev
        targets, tidx, cost = w._table()
        self.targets[k] = targets
        self.tidx[k] = tidx
        self.ctg[k] = np.inf
        self.ctg[k, :cost.shape[0], :cost.shape[1]] = cost
        self.waypoints[k] = w.waypoints()
        if env._obs is not None:
            self.obs[k] = env._obs
        if self.nominal is not None:
            self.nominal.load(k)

    def advance(self, u: np.ndarray, active: np.ndarray, u_hat: np.ndarray | None = None,
                trees: np.ndarray | None = None, counts: np.ndarray | None = None,
                dev: np.ndarray | None = None, corrected: np.ndarray | None = None) -> None:
        """Apply ``u`` (B, N, 2) m/s to the copies with ``active`` (B,) bool (validated
        commands, the filter's output or the clipped actions), in one compiled call; the
        shield's tree, nominal, deviation and corrected flags of each copy where there is a
        shield. Results in :attr:`obs`, :attr:`rew`, :attr:`trunc`, :attr:`info`; the active
        copies' envs are behind until :meth:`sync` (at once where their next step reads
        them)."""
        u = np.ascontiguousarray(u, dtype=np.float64)
        self.calls += 1
        args = (u, u if u_hat is None else np.ascontiguousarray(u_hat, dtype=np.float64),
                self._no_tree if trees is None else trees,
                self._no_counts if counts is None else counts,
                self._zeros if dev is None else dev,
                self._no_corrected if corrected is None else corrected,
                np.ascontiguousarray(active, dtype=np.bool_))
        self._call(*args)
        self.behind |= args[-1]
        if self.nominal is not None:
            self.nominal.plan(args[-1])
        if self._eager:
            for k in np.flatnonzero(active).tolist():
                self.sync(k)
                if self._caller[0] or self._caller[1]:
                    fill_caller_blocks(self.envs[k], self.obs[k], self._caller[0])
        for k in np.flatnonzero(self.collided & active).tolist():
            env = self.envs[k]  # the exact per-robot collision cost, as the env's _costs
            hit = collided_robots(self.bodies(k), env.scenario.obstacles, env.limits)
            self.info[_ROW["cost"], k] += hit.astype(np.float32)

    def bodies(self, k: int) -> np.ndarray:
        """Copy k's body centres (N, 2) (``World.bodies``)."""
        if self.unicycle is None:
            return self.x[k]
        return self.unicycle.body_centers(self.x[k], self.th[k])

    def _call(self, u, u_hat, trees, counts, dev, corrected, active) -> None:
        """The kernel call for every copy (the inactive ones are skipped inside)."""
        assert self._maps is not None
        a, n = self._maps.arrays, self._maps.lengths
        K.env_batch(self.x, self.th, u, self._mi, a["lo"], a["hi"], a["groups"], a["obs"], n["obs"],
                    self.targets, self.tidx, a["nodes"], n["nodes"], self.ctg, a["sgrid"],
                    n["sgrid"], a["sites"], a["radii"], a["rsites"], a["rradii"],
                    a["rdiscs"], a["rz"], self.prev, self.steps, self.max_cycles, trees,
                    counts, u_hat, dev, corrected, a["ep"], self._ip, active, self.obs,
                    self.rew, self.trunc, self.info, self.collided, self.waypoints,
                    self.lam_edges, self.lam_count, self.lam_vals, self.hints)


#: the kernel's map constants (:data:`mlccst_env.kernels.env_step.MAP_FIELDS`) as
#: :class:`~mlccst_env.kernels.map_stack.MapStack` stacks them
_LAYOUT = {"lo": None, "hi": None, "groups": None, "obs": OBSTACLE_LAYOUT, "nodes": "rows",
           "sgrid": SAMPLE_GRID_LAYOUT, "sites": None, "radii": None, "rsites": None,
           "rradii": None, "rdiscs": None, "rz": None, "ep": None}


def _switches(env, lambda2: bool) -> np.ndarray:
    """The kernel's integer switches (:data:`~mlccst_env.kernels.env_step.IP_FIELDS`) of
    ``env``'s settings (every batched copy has the same)."""
    lay = env.obs_layout
    caller = _caller_scripted(env)
    ip = {"reward_task": env.reward_kind == "task", "k": lay.neighbours,
          "ko": lay.obstacle_points, "held": lay.held_edges, "correction": lay.correction,
          "with_lambda2": int(lambda2), "num_subgroups": env.scenario.num_subgroups,
          "time_left": lay.time_left, "in_region": lay.in_region,
          "scripted": (K.env_step.SCRIPTED_CALLER if caller
                       else K.env_step.SCRIPTED_TASK if lay.scripted
                       else K.env_step.SCRIPTED_NONE),
          "clock": lay.progress_clock, "unicycle": _unicycle(env) is not None}
    return np.array([ip[f] for f in K.env_step.IP_FIELDS], dtype=np.int64)


def _map(env, penalties: tuple[float, float]) -> dict:
    """The kernel's constants of ``env``'s map and the settings that enter them
    (:data:`_LAYOUT`'s names)."""
    from ..world.scene import scene
    from ..world.success import SUCCESS_TOL, success_regions

    sc, lim, lay = env.scenario, env.limits, env.obs_layout
    sn = scene(sc)
    lo, hi = sc.inner_workspace
    rm = sn.roadmap
    sites, radii = sn.task_regions
    rs, rr, rd = success_regions(sc)
    cp, ip_ = penalties
    ep = {"dt": lim.dt, "progress_scale": lim.dt * lim.u_max,
          "team_weight": env.team_reward, "disconnect_penalty": env.disconnect_penalty,
          "region_reward": env.region_reward, "success_reward": env.success_reward,
          "success_tol": SUCCESS_TOL, "correction_coef": cp / lim.u_max**2,
          "intervention_penalty": ip_, "r_comm": lim.r_comm, "clearance": rm.clearance,
          "held_step": lim.u_max * lim.dt, "u_max": lim.u_max,
          "r_safe_tol": lim.r_safe - GEOM_TOL, "r_obs_tol": lim.r_obs - GEOM_TOL,
          "progress_weight": env.progress_reward, "k_p": 0.0, "k_c": 0.0,
          "nominal_u_max": lim.u_max, "projection_distance": 0.0, "max_angular_velocity": 0.0}
    uni = _unicycle(env)
    if uni is not None:
        ep.update(projection_distance=uni.projection_distance,
                  max_angular_velocity=uni.max_angular_velocity)
    nominal = env._scripted_policy if lay.scripted else None
    if nominal is not None:  # the plain controller's gains (TaskPolicy)
        ep.update(k_p=nominal.k_p, k_c=nominal.k_c, nominal_u_max=nominal.u_max)
    return {"lo": np.asarray(lo, dtype=np.float64), "hi": np.asarray(hi, dtype=np.float64),
            "groups": np.asarray(sc.groups, dtype=np.int64),
            "obs": sc.obstacles.kernel_arrays(),
            "nodes": np.asarray(rm.nodes, dtype=np.float64).reshape(-1, 2),
            "sgrid": sn.sample_grid, "sites": sites, "radii": radii,
            "rsites": np.asarray(rs, dtype=np.float64).reshape(-1, 2),
            "rradii": np.asarray(rr, dtype=np.float64),
            "rdiscs": np.asarray(rd, dtype=np.bool_),
            "rz": np.array([s.behavior is Behavior.RENDEZVOUS for s in sc.subgroups],
                           dtype=np.bool_),
            "ep": np.array([ep[f] for f in K.env_step.EP_FIELDS], dtype=np.float64)}


def _same_scenario(a, b) -> bool:
    """The two scenarios are the same map: subgroups, obstacles, workspace, limits."""
    if a is b:
        return True
    if (a.limits != b.limits or a.dt != b.dt or a.num_subgroups != b.num_subgroups
            or [s.behavior for s in a.subgroups] != [s.behavior for s in b.subgroups]):
        return False
    pairs = ((a.groups, b.groups), (a.sites, b.sites), (a.radii, b.radii),
             (a.workspace, b.workspace), (a.obstacles.vertices, b.obstacles.vertices),
             (a.obstacles.offsets, b.obstacles.offsets))
    return all(np.array_equal(p, q) for p, q in pairs)


def _dynamics(env):
    """The dynamics of ``env``'s robots: its world's, else the one its worlds get."""
    return env.world.dynamics if env.world is not None else make_dynamics(env.dynamics_name)


def _unicycle(env) -> Unicycle | None:
    """The unicycle model of ``env``'s robots, or None for single integrators."""
    dyn = _dynamics(env)
    return dyn if isinstance(dyn, Unicycle) else None


def _same_settings(a, b) -> bool:
    """Two envs the kernel may step in one batch: the same robots and the same settings that
    enter it (their maps may differ)."""
    return (a.possible_agents == b.possible_agents and a.obs_layout == b.obs_layout
            and _unicycle(a) == _unicycle(b)
            and a.nominal == b.nominal
            and a.limits == b.limits and a.reward_kind == b.reward_kind
            and a.team_reward == b.team_reward and a.team_reward_scope == b.team_reward_scope
            and a.disconnect_penalty == b.disconnect_penalty
            and a.region_reward == b.region_reward and a.success_reward == b.success_reward
            and a.progress_reward == b.progress_reward)
