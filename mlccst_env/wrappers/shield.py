"""PettingZoo parallel wrapper that filters the joint action through :class:`MLCCSTFilter`.

The wrapper is a thin adapter: it turns the agents' actions into the nominal joint velocity
u_hat (m/s, the env's own action semantics), calls the filter on the current positions, steps
the wrapped env with the actions that command the filtered u*, and adds the filter's
deterministic figures to ``infos[agent]`` as flat ``shield_*`` keys (numeric, the same keys
for every agent from ``reset()`` on; :mod:`mlccst_env.shield.report` has the table and the
status codes). Timings and the full :class:`ShieldReport` (status string, edges, message)
stay on the wrapper (``last_report``, ``stats``), because PettingZoo's seed test compares
infos exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from .. import validation as V
from ..errors import ConfigError, InputError
from ..geometry import as_points
from ..metrics import is_collision
from ..shield import MLCCSTFilter, ShieldReport
from ..shield.report import neutral_info
from ..world.limits import LIMIT_NAMES

__all__ = ["MLCCSTShield", "ShieldStats"]


@dataclass
class ShieldStats:
    """Running totals of a shielded env since construction (``reset_stats()`` clears them).

    ``fallbacks`` counts the steps that ended on a fallback tier (``relaxed``, ``zero``);
    ``solver_failures`` the QP tiers whose backend failed (raised, returned nothing usable)
    rather than proved the problem infeasible: a broken backend shows here, a hard geometry
    in ``status_counts`` (``held``, ``relaxed``, ``zero``)."""

    steps: int = 0
    intervened: int = 0
    fallbacks: int = 0
    solver_failures: int = 0
    backtracks: int = 0
    collisions: int = 0
    disconnections: int = 0
    status_counts: dict = field(default_factory=dict)
    time_total: float = 0.0
    time_graph: float = 0.0
    time_tree: float = 0.0
    time_qp: float = 0.0

    def add(self, rep: ShieldReport, collided: bool, disconnected: bool) -> None:
        self.add_figures(rep.status, rep.intervened, rep.fallback, rep.solver_failures,
                         rep.backtracks, collided, disconnected)
        self.time_total += rep.time_total
        self.time_graph += rep.time_graph
        self.time_tree += rep.time_tree
        self.time_qp += rep.time_qp

    def add_figures(self, status: str, intervened: bool, fallback: bool, solver_failures: int,
                    backtracks: int, collided: bool, disconnected: bool) -> None:
        """One step's figures without a report (the batched env's compiled path, which
        times the batch, not the copies)."""
        self.steps += 1
        self.intervened += int(intervened)
        self.fallbacks += int(fallback)
        self.solver_failures += int(solver_failures)
        self.backtracks += backtracks
        self.collisions += int(collided)
        self.disconnections += int(disconnected)
        self.status_counts[status] = self.status_counts.get(status, 0) + 1

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["status_counts"] = dict(self.status_counts)
        d["intervened_fraction"] = self.intervened / self.steps if self.steps else 0.0
        d["mean_filter_ms"] = 1e3 * self.time_total / self.steps if self.steps else 0.0
        return d


def _check_wrappable(env) -> None:
    """Refuse what is not a ``los_coordination`` parallel env (an instance), naming it."""
    from ..envs.los_coordination import LOSCoordinationEnv

    base = getattr(env, "unwrapped", None)
    if isinstance(env, ParallelEnv) and isinstance(base, LOSCoordinationEnv):
        return
    what = (f"the class {env.__name__}" if isinstance(env, type)
            else f"{type(env).__name__} {env!r}" if isinstance(env, str | int | float)
            else type(env).__name__)
    hint = ""
    if isinstance(env, type):
        pass
    elif isinstance(env, AECEnv):
        hint = " (an AEC env: wrap mlccst_env.parallel_env(...) and convert after, if needed)"
    elif hasattr(env, "observation_space") and hasattr(env, "action_space"):
        hint = (" (a Gymnasium env: for the centralised view pass shield='mlccst' to "
                "gymnasium.make)")
    raise ConfigError(f"MLCCSTShield wraps a los_coordination parallel env instance "
                      f"(mlccst_env.parallel_env(...)), got {what}{hint}")


class MLCCSTShield(BaseParallelWrapper):
    """Filter every joint action of a ``los_coordination`` parallel env.

    :param env: a :class:`~mlccst_env.los_coordination.LOSCoordinationEnv` (or a wrapper of one).
    :param method: ``"mlccst"``, ``"fixed"``, ``"mccst"`` or ``"none"``.
    :param correction_penalty: weight c >= 0 of the reward term ``-c |u_i - u_hat_i|^2 / u_max^2``
        on each robot's own correction; 0 (off) by default.
    :param intervention_penalty: weight b >= 0 of the reward term ``-b`` on each step the
        filter corrected this robot's command (``shield_corrected``: changed beyond what the
        speed limit alone does); 0 (off) by default. Unlike the quadratic term it does not
        vanish for small corrections, which is what the intervention rate counts.
    :param params: :class:`~mlccst_env.shield.ShieldParams` fields (the filter's knobs, e.g.
        ``solver="osqp"``, ``gamma=5``). The world limits (``r_comm``, ``dt``, ...) come from
        the env, so that the env and the filter agree; naming one here is an error.

    ``infos[agent]`` gets, beside the env's own keys, ``shield_status`` (integer code:
    :data:`~mlccst_env.shield.report.STATUS_CODES`, -1 at reset), ``shield_intervened``,
    ``shield_fallback``, ``shield_unsafe``, ``shield_deviation`` (this robot's
    |u_i - u_hat_i|^2), ``shield_spans_team``, ``shield_spans_subgroup``,
    ``shield_backtracks``, ``shield_num_edges``, ``shield_num_broken_edges``,
    ``shield_solver_failures`` (:data:`~mlccst_env.shield.report.INFO_KEYS`), with neutral
    values in the reset infos; and it adds 1 to the env's safe-RL ``cost`` when it corrected the
    robot's command (``shield_corrected``), so ``infos[agent]["cost"]`` counts corrections
    behind the shield and collisions / disconnections without it.
    ``last_report`` is the last :class:`ShieldReport` (``status`` as a string, edges,
    message, timings); ``stats`` the running :class:`ShieldStats`; ``last_nominal`` /
    ``last_applied`` the (N, 2) velocities in m/s (nominal and applied).
    """

    def __init__(self, env, method: str = "mlccst", correction_penalty: float = 0.0,
                 intervention_penalty: float = 0.0, **params):
        _check_wrappable(env)
        super().__init__(env)
        base = env.unwrapped
        if env is not base and getattr(base, "actions_through_nominal", False):
            # the certified velocity goes back through the wrappers as an env action, which
            # the env would read as a sub-goal, a hold or a vote, not as the velocity itself
            raise ConfigError("an env whose actions go through its nominal controller "
                              "(action_mode='subgoal', hold_in_region, hold_escape, "
                              "escape_trigger) needs MLCCSTShield directly over it, not over "
                              f"{type(env).__name__}")
        clash = sorted(set(params) & set(LIMIT_NAMES))
        if clash:
            raise ConfigError(
                f"{clash} are world limits, not shield parameters; pass them to the env as "
                f"params={{...}} so the env and the filter agree"
            )
        self.correction_penalty = V.number("", "correction_penalty", correction_penalty,
                                           low=0.0)
        self.intervention_penalty = V.number("", "intervention_penalty", intervention_penalty,
                                             low=0.0)
        self.filter = MLCCSTFilter.from_scenario(base.scenario, method=method,
                                                 dynamics=base.dynamics_name, **params)
        self._knobs = dict(params)
        self._scenario = base.scenario  # the scenario the filter was built for
        self.method = method
        self.stats = ShieldStats()
        self.last_report: ShieldReport | None = None
        self.last_nominal: np.ndarray | None = None
        self.last_applied: np.ndarray | None = None

    @property
    def params(self):
        """The filter's knobs (:class:`~mlccst_env.shield.ShieldParams`)."""
        return self.filter.params

    @property
    def limits(self):
        """The world limits the filter enforces (the env's)."""
        return self.filter.limits

    def reset(self, seed=None, options=None):
        self.reset_filter()
        obs, infos = self.env.reset(seed=seed, options=options)
        self.sync_scenario()
        for info in infos.values():
            info.update(neutral_info())
        return obs, infos

    def sync_scenario(self) -> None:
        """Rebuild the filter when the env's scenario changed (``scenario="random"``: a new
        map at every reset; :meth:`reset` calls it, the centralised Gymnasium view too)."""
        base = self.unwrapped
        if base.scenario is not self._scenario:
            self.filter = MLCCSTFilter.from_scenario(base.scenario, method=self.method,
                                                     dynamics=base.dynamics_name, **self._knobs)
            self._scenario = base.scenario

    def reset_filter(self) -> None:
        """Forget the episode's filter state (tree, last report) without resetting the env;
        :meth:`reset` calls it (the centralised Gymnasium view too). ``last_nominal`` /
        ``last_applied`` keep the controls of the last step taken (a vector env resets right
        after it)."""
        self.filter.reset()
        self.unwrapped.enforced_edges = None
        self.unwrapped.shield_correction = None
        self.last_report = None

    def render(self, mode: str | None = None):
        """The env's :meth:`~mlccst_env.envs.LOSCoordinationEnv.render` (``mode`` checked),
        with the tree this wrapper enforced drawn in red."""
        return self.env.render(mode) if mode is not None else self.env.render()

    def reset_stats(self) -> None:
        self.stats = ShieldStats()

    def _filter(self, u_hat: np.ndarray) -> tuple[np.ndarray, ShieldReport]:
        """Filter the validated nominal ``u_hat`` (N, 2) m/s at the env's state; sets what
        the env's observation shows of it (tree, correction) and the wrapper's records."""
        base = self.unwrapped
        world = base.world
        u, rep = self.filter.filter_checked(world.positions, u_hat, world.headings)
        self.last_report, self.last_nominal = rep, u_hat
        base.enforced_edges = rep.edges if self.method != "none" else None
        if base.obs_layout.correction:  # what an observation with correction=True shows
            base.shield_correction = u - u_hat
        return u, rep

    def _penalty(self, rep: ShieldReport) -> np.ndarray | None:
        """The reward penalty (N,) of this wrapper's weights (``None`` when both are 0)."""
        if not (self.correction_penalty or self.intervention_penalty):
            return None
        return (self.correction_penalty / self.limits.u_max**2) * rep.deviation_per_robot \
            + self.intervention_penalty * rep.corrected

    def _record(self, rep: ShieldReport) -> None:
        """Add the step to :attr:`stats` (collision / disconnection of the state reached)."""
        c = self.unwrapped.world.connectivity()
        collided = is_collision(c.min_robot_distance, c.min_obstacle_distance, self.limits)
        disconnected = not (c.connected and all(c.subgroup_connected))
        self.stats.add(rep, collided, disconnected)

    def step_array(self, u_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool,
                                                      ShieldReport]:
        """One shielded step on arrays, for a wrapper directly over the env: the validated
        nominal ``u_hat`` (N, 2) m/s (``env.actions_to_array``) is filtered and applied;
        returns ``(observations (N, dim), rewards (N,) with this wrapper's penalties,
        truncated, report)``. :meth:`step` is this plus PettingZoo's dicts and the infos
        (``env.robot_info_arrays()`` and ``report.robot_infos`` for array consumers)."""
        base = self.unwrapped
        if self.env is not base:
            raise InputError("step_array needs the shield directly over the env (no wrapper "
                             "in between); use step()")
        base.check_can_step()
        u_hat = as_points(u_hat, "u_hat", len(base.possible_agents))
        u, rep = self._filter(u_hat)
        self.last_applied = u  # the env applies the certified u exactly
        obs, rew, trunc = base.advance(u)
        pen = self._penalty(rep)
        if pen is not None:
            rew = rew - pen
        self._record(rep)
        return obs, rew, trunc, rep

    def step(self, actions):
        base = self.unwrapped
        base.check_can_step()  # before reset() / after the end: refused, no filter call
        u_hat = base.actions_to_array(actions)  # validates agents, shapes, NaN; m/s
        u, rep = self._filter(u_hat)
        if self.env is base:  # nothing in between: the env applies the certified u exactly
            self.last_applied = u
            obs, rew, term, trunc, infos = base._step_array(u)
        else:  # through the wrappers in between, in the env's own action scale
            filtered = base.velocity_to_action(u)
            # what the env applies: u up to one rounding of the scale (float64 throughout)
            self.last_applied = base.actions_to_array(filtered)
            obs, rew, term, trunc, infos = self.env.step(filtered)
        agents = base.possible_agents
        # each robot's shield infos (report.robot_infos' keys and values, in their order):
        # the team's figures in one update, then the robot's own three
        template = rep.info_template()
        sub = rep.spans_subgroups.tolist()
        for a, d, c, g in zip(agents, rep.deviation_per_robot.tolist(), rep.corrected.tolist(),
                              base.world.groups.tolist(), strict=True):
            info = infos.get(a)
            if info is not None:
                info.update(template)
                info["shield_corrected"] = c
                info["shield_deviation"] = d
                info["shield_spans_subgroup"] = sub[g]
                info["cost"] = info.get("cost", 0.0) + float(c)  # the env's, plus corrected
        pen = self._penalty(rep)
        if pen is not None:
            for a, c in zip(agents, pen.tolist(), strict=True):
                if a in rew:
                    rew[a] -= c
        self._record(rep)
        return obs, rew, term, trunc, infos
