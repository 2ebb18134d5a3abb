"""The nominal controllers of a batched env's copies on arrays: :class:`BatchNominal`.

Where a copy's actions or observation go through its nominal controller (``scripted=True``
with ``nominal="escape"``, the progress clock, ``hold_in_region``, ``hold_escape``,
``escape_trigger``), the controller's state is Python (``agents.EscapePolicy``'s stall
history, kept slots and escape; the env's progress clock) and, without this class, every copy
is synced and planned in Python after every step. :class:`BatchNominal` keeps that state in
arrays with a leading copy axis beside :class:`~.batch.BatchAdvance`'s, plans every copy in
one compiled call after the advance (:func:`mlccst_env.kernels.nominal.nominal_batch`: the
clock, the stall decision, the chain, the roadmap's waypoints, the command and the
observation blocks) and maps the actions through the controller for every copy at once
(:meth:`velocities`). Only an escape's start (its new kept slots, about once per 60 steps
of a stalled copy) runs Python, for that copy.

It applies to the package's own two controllers, either body and either action mode (the
sub-goal actions' commands are :func:`~mlccst_env.kernels.nominal.nominal_commands` on the LOS
graph the plan kept; :meth:`supports`); a user's own controller class keeps the Python path.
A copy's policy and env are written from the arrays when its env is synced (:meth:`sync`)
and read back after a reset or a step in Python (:meth:`load`), so whoever reads a copy sees
what it would without this class (tested copy for copy against each copy's PettingZoo env).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..kernels.nominal import FP_FIELDS, IP_FIELDS, MODES, nominal_batch, nominal_commands
from .actions import hold_share, subgoal_offsets, to_velocity
from .episode import CLOCK_PROGRESS
from .observation import CLOCK_CAP, CLOCK_STEPS

__all__ = ["BatchNominal"]


def _policy_class(env):
    from ..agents import EscapePolicy, TaskPolicy

    return EscapePolicy if env.nominal == "escape" else TaskPolicy


def _hub(scenario) -> np.ndarray:
    from ..agents.escape import _hub as hub

    return hub(scenario)


class BatchNominal:
    """The copies' nominal controllers on arrays (module docstring), beside ``advance`` (a
    :class:`~.batch.BatchAdvance`, whose map stack, positions, targets and waypoints it
    reads); build it with :meth:`build` (None where it does not apply).

    :ivar cmd: each copy's controller command (B, N, 2) m/s of its current state.
    :ivar escaping: (B,) bool whether each copy's last plan escapes a stall.
    """

    def __init__(self, advance):
        self.advance = advance
        ref = advance.envs[0]
        pol = ref._scripted_policy
        b, n = advance.b, advance.n
        self.escape = ref.nominal == "escape"
        lay = ref.obs_layout
        window = pol.window if self.escape else 1
        self.hist = np.zeros((b, window + 1))
        self.hlen = np.zeros(b, dtype=np.int64)
        self.left = np.zeros(b, dtype=np.int64)
        self.escapes = np.zeros(b, dtype=np.int64)
        self.requested_escapes = np.zeros(b, dtype=np.int64)
        self.req = np.zeros(b, dtype=bool)
        self.chain = np.zeros((b, n), dtype=bool)
        self.slots = np.zeros((b, n, 2))
        self.has_slots = np.zeros(b, dtype=bool)
        self.offsets = np.zeros((b, n, 2))
        self.hub = np.zeros((b, 2))
        self.clock = np.zeros((b, 2))
        self.plan_t = np.zeros((b, n, 2))
        self.plan_w = np.zeros((b, n, 2))
        self.cmd = np.zeros((b, n, 2))
        self.rdist = np.zeros((b, n))
        self.tdist = np.zeros((b, n))
        self.escaping = np.zeros(b, dtype=bool)
        self.start = np.zeros(b, dtype=np.int64)
        self.sctg = np.zeros((b, 0, n))
        self.dist = np.zeros((b, 0, 0))
        #: no kept LOS graphs (an advance without lambda_2 keeps none)
        self._no_graphs = np.full(b, -1, dtype=np.int64)
        #: each copy's waypoint hints toward its plan (kernels.waypoints_hinted)
        self.hints = np.full((b, n, 1), -1, dtype=np.int64)
        #: the LOS graph of each copy's state (the plan's), for the sub-goal commands
        self.edges = np.zeros((b, max(n * (n - 1) // 2, 1), 2), dtype=np.int64)
        self.edge_count = np.zeros(b, dtype=np.int64)
        ip = {"escape": self.escape, "window": window,
              "trigger_window": pol.trigger_window if self.escape else 1,
              "duration": pol.duration if self.escape else 1,
              "clock": lay.progress_clock,
              "clock_col": lay.slice("progress_clock").start if lay.progress_clock else 0,
              "scripted": bool(lay.scripted and self.escape),
              "scripted_col": lay.slice("scripted").start if lay.scripted else 0,
              "num_subgroups": ref.scenario.num_subgroups,
              "unicycle": advance.unicycle is not None}
        self._ip = np.array([int(ip[f]) for f in IP_FIELDS], dtype=np.int64)
        # no policy: the progress clock alone (its command is not read)
        fp = {"min_progress": getattr(pol, "min_progress", 0.0),
              "follow_far": getattr(pol, "follow_far", 0.0),
              "follow_near": getattr(pol, "follow_near", 0.0), "k_p": getattr(pol, "k_p", 0.0),
              "k_c": getattr(pol, "k_c", 0.0),
              "nominal_u_max": getattr(pol, "u_max", 0.0), "clock_progress": CLOCK_PROGRESS,
              "clock_steps": CLOCK_STEPS, "clock_cap": CLOCK_CAP}
        self._fp = np.array([float(fp[f]) for f in FP_FIELDS], dtype=np.float64)
        modes = pol.modes if self.escape else ("follow",)
        self._modes = np.array([MODES.index(m) for m in modes], dtype=np.int64)
        self._hold = (ref.hold_in_region, float(ref.hold_fade), ref.hold_escape,
                      ref.escape_trigger)
        #: the sub-goal actions' range (m), or None for command actions
        self._subgoal = float(ref.subgoal_range) if ref.action_mode == "subgoal" else None
        bound = ref.action_spaces[ref.possible_agents[0]].high[0]  # the box (float32)
        self._bound = bound
        self._u_max, self._scale = ref.limits.u_max, ref.action_scale

    @staticmethod
    def supports(env) -> bool:
        """Whether the arrays reproduce ``env``'s controller (module docstring)."""
        pol = env._scripted_policy
        if pol is None:  # the plain controller's progress clock, no controller needed
            return env.nominal == "task"
        return type(pol) is _policy_class(env)

    @classmethod
    def build(cls, advance) -> BatchNominal | None:
        """The copies' controllers on arrays, or None unless every copy is supported."""
        if not all(cls.supports(e) for e in advance.envs):
            return None
        return cls(advance)

    def resize(self, v: int) -> None:
        """Room for roadmaps of ``v`` nodes (the map stack's capacity; every copy reloads)."""
        b, n = self.advance.b, self.advance.n
        self.sctg = np.full((b, v, n), np.inf)
        self.dist = np.full((b, v, v), np.inf)
        self.hints = np.full((b, n, v + 1), -1, dtype=np.int64)

    # ------------------------------------------------------------------ the step
    def plan(self, active: np.ndarray) -> None:
        """Plan the ``active`` copies after their advance (module docstring); writes their
        clock and scripted blocks into the advance's observations."""
        self._call(1, active)
        started = np.flatnonzero((self.start != 0) & active).tolist() if self.escape else []
        if started:
            for k in started:
                self._start_escape(k)
            self._call(2, active)

    def _call(self, stage: int, active: np.ndarray) -> None:
        adv = self.advance
        a, n = adv._maps.arrays, adv._maps.lengths
        nominal_batch(stage, adv.x, adv.th, adv._mi, a["groups"], a["obs"], n["obs"], a["sites"],
                      a["radii"], a["rsites"], a["rradii"], a["rdiscs"], a["rz"], a["ep"],
                      a["nodes"], n["nodes"], self.dist, adv.targets, adv.waypoints,
                      adv.steps, self.hist, self.hlen, self.left, self.escapes, self.req,
                      self.chain, self.slots, self.has_slots, self.sctg, self.offsets,
                      self.hub, self.clock, self._ip, self._fp, self._modes,
                      np.ascontiguousarray(active, dtype=np.bool_), self.plan_t, self.plan_w,
                      self.cmd, self.rdist, self.tdist, self.escaping, self.start, self.edges,
                      self.edge_count, self.hints, adv.lam_edges,
                      adv.lam_count if adv.lambda2 else self._no_graphs, adv.obs)

    def _start_escape(self, k: int) -> None:
        """Start copy k's escape in the arrays (``EscapePolicy._start``)."""
        env = self.advance.envs[k]
        pol = env._scripted_policy
        x = self.advance.x[k]
        base = self.slots[k] if self.has_slots[k] else self.advance.targets[k]
        slots = pol.escape_slots(env.scenario, x, env.world.groups, base)
        self._set_slots(k, slots)
        self.chain[k] = self.tdist[k] > pol.follow_far
        self.left[k] = pol.duration
        self.escapes[k] += 1
        self.offsets[k] = pol.scatter_offsets(int(self.escapes[k]),
                                              int(self.advance.steps[k]), len(x))
        if self.start[k] == 2:
            self.requested_escapes[k] += 1

    def _set_slots(self, k: int, slots: np.ndarray | None) -> None:
        self.has_slots[k] = slots is not None
        if slots is None:
            return
        self.slots[k] = slots
        rm = self.advance.envs[k].world.roadmap
        cost = rm.cost_to_go(np.ascontiguousarray(slots, dtype=np.float64))
        self.sctg[k] = np.inf
        self.sctg[k, :cost.shape[0]] = cost

    def velocities(self, actions: np.ndarray) -> np.ndarray:
        """The copies' commands (B, N, 2) m/s of validated ``actions`` (B, N, dim) through
        their controllers (``envs.actions.through_nominal`` of every copy at once): the vote
        of ``escape_trigger``, the holds, then the clip (command actions) or the controller
        toward its plan moved by the actions (sub-goals)."""
        hold_in, fade, hold_escape, trigger = self._hold
        a = actions
        if trigger:
            vote = np.clip(a[:, :, 2], -self._bound, self._bound).mean(axis=1)
            self.req |= vote > 0.0
            a = a[:, :, :2]
        keep = None  # the share (B, N) of each robot's correction that applies
        if hold_in or hold_escape:
            keep = np.ones(a.shape[:2])
            if hold_in:
                keep = hold_share(self.rdist, fade)
            if hold_escape:
                keep[self.escaping] = 0.0
        if self._subgoal is not None:  # the controller toward its plan moved by the actions
            off = subgoal_offsets(a, self._bound, self._subgoal)
            if keep is not None:
                off = off * keep[..., None]
            adv = self.advance
            m = adv._maps.arrays
            return nominal_commands(adv.x, adv._mi, m["groups"], m["rz"], self.plan_t + off,
                                    self.plan_w + off, self.edges, self.edge_count, self._fp)
        u = to_velocity(a, self._u_max, self._scale)
        if keep is None:
            return u
        held = keep < 1.0
        if held.any():
            nom = self.cmd[held]
            u[held] = nom + keep[held][:, None] * (u[held] - nom)
        return u

    # ------------------------------------------------------------------ copies
    def sync(self, k: int) -> None:
        """Write copy k's controller state from the arrays into its env and policy (its
        world is already synced: :meth:`BatchAdvance.sync`)."""
        env = self.advance.envs[k]
        w = env.world
        env._clock = [float(self.clock[k, 0]), int(self.clock[k, 1])]
        pol = env._scripted_policy
        targets = self.plan_t[k].copy()
        if self.escape:
            pol._world, pol._last_step = w, w.steps
            pol._history = deque(self.hist[k, :self.hlen[k]].tolist(), maxlen=pol.window + 1)
            pol._slots = self.slots[k].copy() if self.has_slots[k] else None
            pol._slot_table = None
            pol._left = int(self.left[k])
            pol._chain = self.chain[k].copy()
            pol._offsets = self.offsets[k].copy()
            pol.escapes = int(self.escapes[k])
            pol.requested_escapes = int(self.requested_escapes[k])
            pol.escaping = bool(self.escaping[k])
            pol._requested = bool(self.req[k])
            if pol._slots is not None and np.array_equal(targets, pol._slots):
                targets = pol._slots
        if targets is not getattr(pol, "_slots", None) and np.array_equal(targets, w.targets):
            targets = w.targets
        if pol is not None:
            env._plan = (w.steps, w, (targets, self.plan_w[k].copy()))

    def load(self, k: int) -> None:
        """Read copy k's controller state (after a reset or a step in Python) into the
        arrays, planning its current state if its env has not yet (as its next action
        would)."""
        env = self.advance.envs[k]
        w = env.world
        if w is None:
            return
        pol = env._scripted_policy
        rm = w.roadmap
        v = len(rm.nodes)
        self.hints[k] = -1
        self.dist[k] = np.inf
        self.dist[k, :v, :v] = rm.dist
        self.hub[k] = _hub(env.scenario)
        plan = env._nominal_plan()
        if plan is None:  # no controller: the world's own plan, no command
            self.plan_t[k], self.plan_w[k] = w.targets, w.waypoints()
            self.cmd[k] = 0.0
        else:
            self.plan_t[k], self.plan_w[k] = plan
            self.cmd[k] = pol.command(w, *plan)
        self.rdist[k] = env.region_distances()
        self.tdist[k] = w.task_distances()
        edges = w.los_edges()
        self.edges[k, :len(edges)] = edges
        self.edge_count[k] = len(edges)
        self.clock[k] = env._clock
        if not self.escape:
            return
        h = list(pol._history)
        self.hist[k, :len(h)] = h
        self.hlen[k] = len(h)
        self.left[k] = pol._left
        self.escapes[k] = pol.escapes
        self.requested_escapes[k] = pol.requested_escapes
        self.req[k] = pol._requested
        self.escaping[k] = pol.escaping
        n = self.advance.n
        self.chain[k] = pol._chain if len(pol._chain) == n else False
        self.offsets[k] = pol._offsets if len(pol._offsets) == n else 0.0
        self._set_slots(k, pol._slots)
