"""A deadlock-aware task policy: :class:`EscapePolicy`, the plain controller plus an escape.

Behind the MLCCST shield the plain :class:`~.scripted.TaskPolicy` often stalls short of the
task regions: the LOS tree stretched round an obstacle, a subgroup split on both sides of it,
circle robots held off their circles as relays for the others, every robot pressed against
an active barrier row. The QP's answer is then a force equilibrium on the safe set's boundary
(Grover, Liu, Sycara 2020; Wang, Ames, Egerstedt 2017) that the same nominal command never
leaves. Noise does not leave it either; structure does: targets that move the equilibrium.

The policy is :class:`TaskPolicy` (same gains, same roadmap waypoints, same consensus, the
same commands bit for bit) until a **stall**: the team's mean task distance D_ave fell by
less than ``min_progress`` (5 mm) over the last ``window`` (60) steps while the team is not
done (every robot within :data:`~mlccst_env.world.success.SUCCESS_TOL` of its task region). An
**escape** then runs for ``duration`` (60) steps:

1. **Kept slots on the nearest circle points.** Every circle robot's slot becomes the point
   of its circle nearest to it (the circle is its task region: any point of it finishes the
   task), pushed apart along the circle to at least ``slot_gap`` (0.2 m) from its subgroup's
   other slots (:func:`nearest_slots`; without the gap two robots of a subgroup can claim the
   same point and one stays out). When that layout is not one the team can hold LOS connected
   (:func:`mlccst_env.world.tasks.task_configuration_score`, ``slot_choice="auto"``), the
   holdable layout nearest the robots' present angles is taken instead
   (:func:`~mlccst_env.world.tasks.assign_targets` from the present positions). The slots are
   kept after the escape.
2. **Robots farther than** ``follow_far`` **(0.25 m) from their region move as a chain**, until
   they come within ``follow_near`` (0.1 m) of it; how, cycles over the escapes of an
   episode (``mode``):

   - ``"follow"``: in every subgroup the member nearest its region is the leader; every other
     far member follows the member next to it on the way to the leader over the subgroup's
     LOS graph (its breadth-first parent), so the subgroup passes an obstacle through the
     leader's gap, one after the other, instead of stretching round both sides of it;
   - ``"hub_follow"``: the same, and far leaders head for the hub (the task site with the
     least summed distance to the others), so the subgroups gather where the team's links
     are short;
   - ``"team"``: one chain over the team's LOS graph toward the robot nearest the hub, which
     heads for the hub: a team stretched along a corridor moves up as a whole.

The plain law then resumes toward the kept slots and the stall clock restarts. All targets
are reached through the world's roadmap (:mod:`mlccst_env.world.navigation`).

**An escape on request.** :meth:`request` asks for an escape at the next :meth:`plan`: it
starts there if no escape runs, the team is not done and D_ave fell by less than
``min_progress`` over the last ``trigger_window`` (20) steps, a shorter stall than the
``window`` the controller waits for on its own. A policy can so start the escape sooner
(``los_coordination``'s ``escape_trigger`` action); it cannot start one while the team is
still moving, nor hold one back: after ``window`` stalled steps the escape starts anyway.
On the selection seeds a fixed 20-step window finished as many teams as the 60-step one (18
of 20) and 37 steps sooner on average, sooner on some seeds and later on others
(``benchmarks/escape_study.py --variants '{"w20": {"window": 20}}'``): when to call the
escape is a decision, not a constant.

Chosen on the selection seeds 1000-1019 (``benchmarks/escape_study.py`` has the table and
the protocol; ``docs/results.md`` reports the test seeds): team success at 1,500 steps
on ``paper`` at N = 8 rose from 4 to 18 of 20, at N = 16 from 0 to 10, on generated maps
(N = 8) from 3 to 14, with 0 collisions, LOS disconnections and fallbacks. Alternatives
measured there: no gap between the slots (11 at N = 8), every far robot to the hub (11),
the leader itself as target instead of the chain (16 at N = 8, 6 at 16), random sub-goal
offsets added to the cycle (``"scatter"``: 18, 7, 13), a 40-step window (16, 14, 13).

The policy holds per-episode state (the D_ave history, the kept slots, the escape's steps
left): it starts afresh when it sees another :class:`~mlccst_env.world.World` or a step
count that went back, and :meth:`reset` does it by hand. Call :meth:`team_action` (or
:meth:`plan`) once per step, in step order. The batched TorchRL env plans its copies with
the same controller on arrays (``envs.batch_nominal``, ``kernels.nominal``: the same bits,
tested copy for copy), calling :meth:`escape_slots` and :meth:`scatter_offsets` for the
copies whose escape starts.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from .. import validation as V
from ..envs.observation import ObservationLayout
from ..geometry import _kernels
from ..world.tasks import Behavior
from .base import require_world
from .scripted import TaskPolicy

if TYPE_CHECKING:  # pragma: no cover
    from ..scenarios import Scenario
    from ..world import World

__all__ = ["ESCAPE_MODES", "SLOT_CHOICES", "EscapePolicy", "chain_parents", "nearest_slots"]

#: how the far robots move in an escape (module docstring); ``"hub"`` (every far robot to the
#: hub) and ``"scatter"`` (a random offset of ``follow_far`` per far robot) were measured too
ESCAPE_MODES = ("follow", "hub_follow", "team", "hub", "scatter")
#: how an escape picks the kept circle slots (module docstring, item 1)
SLOT_CHOICES = ("auto", "nearest", "reassign")


def nearest_slots(x: np.ndarray, site: np.ndarray, radius: float, gap: float) -> np.ndarray:
    """Slots (n, 2) on the circle (``site``, ``radius``) nearest to the robots ``x`` (n, 2),
    at least ``gap`` apart (chord) where n of them fit: each robot's nearest circle point,
    then the angles of neighbours closer than the gap pushed apart symmetrically (the even
    spread from the first robot's angle when n gaps do not fit on the circle). Robots keep
    their order around the site."""
    n = len(x)
    rel = np.asarray(x, dtype=float) - site
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    if n > 1 and radius > 0 and gap > 0:
        step = 2 * np.arcsin(min(gap / (2 * radius), 1.0))
        order = np.argsort(ang, kind="stable")
        a = ang[order]
        if n * step >= 2 * np.pi:
            a = a[0] + 2 * np.pi * np.arange(n) / n
        else:  # relax: push neighbours closer than the gap apart (compiled, 200 sweeps)
            a = _kernels().relax_angles(np.ascontiguousarray(a, dtype=np.float64), step, 200)
        ang = np.empty(n)
        ang[order] = a
    return site + radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def chain_parents(edges: np.ndarray, groups: np.ndarray, leader: np.ndarray) -> np.ndarray:
    """(N,) each robot's breadth-first parent toward the leader of its group over the LOS
    ``edges`` (E, 2) within the group: ``leader[i]`` is i's group's leader (the same for every
    member); a leader, and a robot its leader does not reach, get the leader. One
    breadth-first search from a virtual root joined to every leader, neighbours in ascending
    index (compiled: :func:`mlccst_env.kernels.chain_parents`)."""
    return _kernels().chain_parents(np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2),
                                    np.ascontiguousarray(groups, dtype=np.int64),
                                    np.ascontiguousarray(leader, dtype=np.int64))


def _hub(scenario) -> np.ndarray:
    """The most central task site: the one with the least summed distance to the others."""
    sites = np.asarray(scenario.sites, dtype=float)
    d = np.linalg.norm(sites[:, None] - sites[None], axis=2).sum(axis=1)
    return sites[int(np.argmin(d))]


class EscapePolicy(TaskPolicy):
    """:class:`TaskPolicy` with the stall escape of the module docstring.

    :param scenario: the scenario (behaviours, ``u_max``).
    :param layout: observation layout for :meth:`predict`, which has no world and so is the
        plain policy's law; use :meth:`team_action`.
    :param k_p: pull gain (1/s). :param k_c: consensus gain (1/s).
    :param window: steps over which a stall is measured.
    :param min_progress: D_ave must fall by at least this much (m) over ``window`` steps.
    :param duration: steps an escape lasts.
    :param follow_far: robots farther than this (m) from their region move as a chain.
    :param follow_near: a robot leaves the chain within this distance (m) of its region.
    :param slot_gap: least chord (m) between the kept slots of a circle subgroup.
    :param mode: the chain modes cycled over the escapes, a sequence of
        :data:`ESCAPE_MODES` or a comma-separated string.
    :param slot_choice: :data:`SLOT_CHOICES`: ``"auto"`` (nearest points unless the team
        cannot hold them), ``"nearest"``, ``"reassign"`` (always the holdable layout).
    :param trigger_window: the stall (steps) a :meth:`request` needs, at most ``window``
        (default: 20, or ``window`` if that is shorter).
    """

    def __init__(self, scenario: Scenario, layout: ObservationLayout | None = None,
                 k_p: float = 2.0, k_c: float = 1.0, *, action_scale: str = "unit",
                 window: int = 60, min_progress: float = 0.005, duration: int = 60,
                 follow_far: float = 0.25, follow_near: float = 0.1, slot_gap: float = 0.2,
                 mode=("follow", "hub_follow", "team"), slot_choice: str = "auto",
                 trigger_window: int | None = None):
        super().__init__(scenario, layout, k_p, k_c, action_scale=action_scale)
        who = "EscapePolicy"
        self.window = V.integer(who, "window", window, low=1)
        self.min_progress = V.number(who, "min_progress", min_progress, low=0.0)
        self.duration = V.integer(who, "duration", duration, low=1)
        self.follow_far = V.number(who, "follow_far", follow_far, low=0.0)
        self.follow_near = V.number(who, "follow_near", follow_near, low=0.0)
        self.slot_gap = V.number(who, "slot_gap", slot_gap, low=0.0)
        modes = tuple(mode.split(",")) if isinstance(mode, str) else tuple(mode)
        if not modes:
            from ..errors import ConfigError

            raise ConfigError(f"{who}.mode needs at least one of {ESCAPE_MODES}")
        self.modes = tuple(V.choice(who, "mode", m, ESCAPE_MODES) for m in modes)
        self.slot_choice = V.choice(who, "slot_choice", slot_choice, SLOT_CHOICES)
        self.trigger_window = V.integer(
            who, "trigger_window", min(20, self.window) if trigger_window is None
            else trigger_window, low=1, high=self.window)
        self._regions: tuple | None = None  # (scenario, its success regions)
        self._hub: tuple | None = None  # (scenario, its hub: _hub)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the episode: the D_ave history, the kept slots, the escape."""
        self._world: World | None = None
        self._last_step = -1
        self._history: deque[float] = deque(maxlen=self.window + 1)
        self._slots: np.ndarray | None = None  # kept slots (N, 2), or None: the world's
        #: (slots, roadmap, target index, cost-to-go) of the kept slots' waypoint table
        self._slot_table: tuple | None = None
        self._left = 0  # steps of the current escape still to run
        self._chain = np.zeros(0, dtype=bool)  # the robots moving as a chain
        self._offsets = np.zeros((0, 2))
        #: the waypoint hints toward the chain's targets (Roadmap.new_target_waypoints)
        self._chain_hints: np.ndarray | None = None
        #: escapes started this episode
        self.escapes = 0
        #: whether the last plan was an escape's
        self.escaping = False
        #: escapes of this episode that a :meth:`request` started
        self.requested_escapes = 0
        self._requested = False

    def request(self) -> None:
        """Ask for an escape at the next :meth:`plan` (module docstring, "on request")."""
        self._requested = True

    def _sync(self, world: World) -> None:
        if world is not self._world:
            require_world(world, f"{type(self).__name__}.plan")
        if world is not self._world or world.steps < self._last_step:
            self.reset()
            self._world = world
        self._last_step = world.steps

    # ------------------------------------------------------------------ the escape
    def _done(self, world) -> bool:
        from ..world.success import SUCCESS_TOL, success_regions

        if self._regions is None or self._regions[0] is not world.scenario:
            self._regions = (world.scenario, success_regions(world.scenario))
        d = world.region_distances(self._regions[1])
        return bool(np.all(d <= SUCCESS_TOL))

    def _stalled(self, world, window: int | None = None) -> bool:
        """D_ave fell by less than ``min_progress`` over the last ``window`` steps (default
        the controller's own) and the team is not done."""
        h, w = self._history, self.window if window is None else window
        return (len(h) > w and h[-1 - w] - h[-1] < self.min_progress
                and not self._done(world))

    def _start(self, world) -> None:
        """Begin an escape: new kept slots, the far robots' chain (module docstring)."""
        x = world.positions
        self._slots = self.escape_slots(world.scenario, x, world.groups,
                                        world.targets if self._slots is None else self._slots)
        self._chain = world.task_distances() > self.follow_far
        self._left = self.duration
        self.escapes += 1
        self._offsets = self.scatter_offsets(self.escapes, int(world.steps), len(x))

    def escape_slots(self, scenario: Scenario, x: np.ndarray, groups: np.ndarray,
                     slots: np.ndarray) -> np.ndarray:
        """The kept slots (N, 2) an escape starts with at positions ``x`` (module docstring,
        item 1), from the present ones ``slots`` (the world's targets before the first):
        what :meth:`plan` does at a stall, as a function (the batched env's compiled
        controller calls it for the copies whose escape starts)."""
        slots = np.array(slots, dtype=float)
        for g, sub in enumerate(scenario.subgroups):  # loop over subgroups (a handful)
            if sub.behavior is Behavior.CIRCLE:
                idx = np.flatnonzero(groups == g)
                slots[idx] = nearest_slots(x[idx], sub.site, float(sub.radius or 0.0),
                                           self.slot_gap)
        if self.slot_choice != "nearest":
            from ..world.tasks import assign_targets, task_configuration, task_configuration_score

            if (self.slot_choice == "reassign"
                    or task_configuration_score(scenario,
                                                task_configuration(scenario, slots)) > 1):
                slots = assign_targets(scenario, x, "holdable")
        return slots

    def scatter_offsets(self, escapes: int, steps: int, n: int) -> np.ndarray:
        """The ``"scatter"`` mode's offsets (n, 2) of the ``escapes``-th escape, started at
        step ``steps``: ``follow_far`` in a direction seeded by both."""
        rng = np.random.default_rng([escapes, steps])
        ang = rng.uniform(-np.pi, np.pi, n)
        return self.follow_far * np.stack([np.cos(ang), np.sin(ang)], axis=1)

    def _targets(self, world) -> np.ndarray:
        """Each robot's target now: its kept slot, or its place in the escape's chain
        (module docstring; compiled: ``kernels.chain_targets``, the batched controllers'
        law, bit for bit the numpy form in ``tests/oracles.py``)."""
        targets = world.targets if self._slots is None else self._slots
        if self._left <= 0:
            return targets
        d = world.task_distances()
        self._chain &= d > self.follow_near
        if not self._chain.any():
            return targets
        if self._hub is None or self._hub[0] is not world.scenario:
            self._hub = (world.scenario, _hub(world.scenario))
        mode = ESCAPE_MODES.index(self.modes[(self.escapes - 1) % len(self.modes)])
        return _kernels().chain_targets(
            world.positions, d, world.groups, world.scenario.num_subgroups, self._chain,
            np.ascontiguousarray(targets, dtype=np.float64), np.int64(mode), self._hub[1],
            self._offsets, np.ascontiguousarray(world.los_edges(), dtype=np.int64))

    # ------------------------------------------------------------------ the law
    def plan(self, world) -> tuple[np.ndarray, np.ndarray]:
        """``(targets (N, 2), waypoints (N, 2))`` of this step (module docstring): the kept
        slots or the escape's targets, and the roadmap's next waypoints toward them. Call it
        once per step, in step order (it advances the episode's stall history); the
        command is :meth:`command` of the plan (:meth:`team_action` does both)."""
        self._sync(world)
        self._history.append(world.mean_task_distance())
        requested, self._requested = self._requested, False
        if self._left <= 0:
            if self._stalled(world):
                self._start(world)
            elif requested and self._stalled(world, self.trigger_window):
                self._start(world)
                self.requested_escapes += 1
        targets = self._targets(world)
        self.escaping = self._left > 0
        if self._left > 0:
            self._left -= 1
            if self._left == 0:
                self._history.clear()
        if targets is world.targets:
            return targets, world.waypoints()
        rm = world.roadmap
        if targets is self._slots:  # the kept slots: their cost-to-go table once, not per step
            t = self._slot_table
            if t is None or t[0] is not targets or t[1] is not rm:
                t = self._slot_table = (targets, rm, *rm.target_table(
                    np.ascontiguousarray(targets, dtype=np.float64)))
            return targets, rm.waypoints(world.positions, targets, (t[2], t[3]))
        shape = (len(targets), len(rm.nodes) + 1)  # the chain's waypoint hints
        if self._chain_hints is None or self._chain_hints.shape != shape:
            self._chain_hints = np.full(shape, -1, dtype=np.int64)
        return targets, rm.new_target_waypoints(world.positions, targets, self._chain_hints)
