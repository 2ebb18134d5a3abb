"""The PettingZoo parallel environment ``los_coordination_v2`` (see :class:`LOSCoordinationEnv`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import logger, spaces
from pettingzoo import ParallelEnv

from .. import validation as V
from ..errors import ConfigError, InputError
from ..geometry import _kernels, as_points
from ..metrics import collided_robots, is_collision
from ..scenarios import MapGenerator, Scenario, scenario_source
from ..scenarios.prefetch import MapPrefetcher, next_map_seed, take_or_generate
from ..world import DYNAMICS, World
from ..world.tasks import SLOT_LAYOUTS
from . import actions as A
from .episode import episode_blocks, tick_clock
from .observation import ObservationLayout, build_observations

if TYPE_CHECKING:  # pragma: no cover
    from ..agents import TaskPolicy
    from .rendering import Renderer

__all__ = ["ACTION_MODES", "INFO_LEVELS", "NOMINALS", "REWARDS", "TEAM_SCOPES",
           "LOSCoordinationEnv"]

#: what the progress reward measures: the task region (v2) or the own slot (v1)
REWARDS = ("task", "slot")
#: whose mean progress the team term of the reward shares
TEAM_SCOPES = ("subgroup", "team")
#: the nominal controllers behind the scripted block and the sub-goal actions
NOMINALS = ("task", "escape")
#: what an action is: the velocity command, or the offset of the nominal controller's target
ACTION_MODES = ("command", "subgoal")
#: ``info_level``: every info, or all but the lambda_2 diagnostics (NaN, not computed)
INFO_LEVELS = ("full", "basic")


class LOSCoordinationEnv(ParallelEnv):
    """Multi-robot task coordination among polygonal obstacles with LOS communication.

    ## Description

    N robots in M subgroups share a walled workspace with polygonal obstacles (built-in
    ``"paper"``: the paper's Fig. 1, 40 robots, 4 subgroups, see :mod:`mlccst_env.scenarios`).
    Subgroups with behaviour ``rendezvous`` gather at their task site; ``circle`` subgroups
    spread on a circle around theirs, each robot toward a slot. The slots form a
    configuration the team can hold LOS connected (``slots="holdable"``,
    :mod:`mlccst_env.world.tasks`). Two robots can communicate when they are within
    ``r_comm`` and the segment between them misses every obstacle (line of sight, LOS). The
    environment itself does not enforce safety or connectivity: wrap it in
    ``mlccst_env.wrappers.MLCCSTShield`` for that. ``infos`` report both.

    ## Action Space

    Per agent ``Box(-1, 1, (2,), float32)`` (one Box object per agent): the planar velocity
    command of the robot's controlled point (single integrator; for the unicycle, the
    look-ahead point) as a fraction of the speed limit, ``u_i = u_max a_i`` m/s. Actions are
    clipped componentwise to the box and the velocity is then scaled back radially to the speed
    limit ``|u_i| <= u_max`` (the box's corners would allow sqrt(2) u_max). With
    ``action_scale="velocity"`` the Box is ``[-u_max, u_max]^2`` and the action is the velocity
    in m/s (v0's semantics). :meth:`velocity_to_action` turns a physical command (m/s, e.g.
    ``TaskPolicy.team_action(world)``) into the action dict (:mod:`mlccst_env.envs.actions`).
    ``None`` or a missing agent means zero velocity. Wrong shapes and NaN/inf raise
    :class:`~mlccst_env.errors.InputError`, an unknown agent
    :class:`~mlccst_env.errors.UnknownAgentError`.

    ## Observation Space

    Per agent ``Box(low, high, (6 + M + 5K + 3K_o + 4H + 2C + 5K_s + 5K_x + T + 2R + 2P + 2S,),
    float32)``;
    52 with the defaults (M = 4, K = 6, K_o = 4, the optional blocks off). Relative vectors
    are ``other - own`` in metres, world frame.

    | index                  | size  | observation                                           |
    |------------------------|-------|-------------------------------------------------------|
    | 0:2                    | 2     | own position (x, y)                                   |
    | 2:2+M                  | M     | subgroup one-hot                                      |
    | 2+M:4+M                | 2     | vector to own task target (site, or circle slot)      |
    | 4+M:6+M                | 2     | vector to next navigation waypoint (= target in sight)|
    | 6+M:6+M+5K             | 5K    | K nearest robots, nearest first: dx, dy, valid,       |
    |                        |       | same_subgroup, los (flags 0/1; padding rows all 0)    |
    | 6+M+5K:6+M+5K+3K_o     | 3K_o  | K_o nearest obstacle boundary samples: dx, dy, valid  |
    | 6+M+5K+3K_o: ... +4H   | 4H    | H tightest edges of the tree the shield held in the   |
    |                        |       | last step: dx, dy, margin = (r_comm - dist) / (u_max  |
    |                        |       | dt) clipped to [-10, 10] (steps to the limit), valid  |
    |                        |       | (zero without a shield and at reset; H = 0: absent)   |
    | next 2C (correction)   | 2C    | the shield's last change of the own command,          |
    |                        |       | (u_i - u_hat_i) / u_max (``correction=True``: C = 1)  |
    | next 5K_s              | 5K_s  | K_s nearest robots of the own subgroup (as the K      |
    |                        |       | block; ``own_neighbours``)                            |
    | next 5K_x              | 5K_x  | K_x nearest robots of other subgroups                 |
    |                        |       | (``other_neighbours``)                                |
    | next T (time_left)     | T     | share of the episode still to run (T = 1 with         |
    |                        |       | ``time_left=True``)                                   |
    | next 2R (in_region)    | 2R    | own in-region flag (within 1 cm of the task region),  |
    |                        |       | share of the team in its regions (``in_region=True``) |
    | next 2P                | 2P    | steps since the team's D_ave last fell by 5 mm / 100, |
    | (progress_clock)       |       | clipped to 3; 1 while the nominal controller escapes  |
    |                        |       | a stall (``progress_clock=True``)                     |
    | last 2S (scripted)     | 2S    | the nominal controller's command, u / u_max           |
    |                        |       | (``scripted=True``: S = 1; what a residual adds to)   |

    ``state()`` (for centralised critics): ``Box((6N,), float32)``, all positions (2N), all
    vectors to the targets (2N), all vectors to the waypoints (2N), robots in index order.

    ## Rewards

    Per robot and step: ``r_i = (1 - w) p_i + w mean_{j in S(i)} p_j - c [disconnected]``
    with the progress ``p_i = (d_i(t) - d_i(t+1)) / (dt u_max)``, where ``d_i`` is the robot's
    distance to its task region (``reward="task"``: the site for rendezvous, the circle
    itself for circle formation; :func:`mlccst_env.metrics.task_distances`, the same number
    the rollout metrics and the evaluation report as D_ave), so the progress lies in [-1, 1]
    for admissible actions and an episode's sum is (start - final distance) / (dt u_max).
    ``reward="slot"`` (v1) measures the distance to the robot's own target instead.
    ``w = team_reward`` in [0, 1] (default 0) shares the mean progress of the robot's
    subgroup (``team_reward_scope="subgroup"``) or of the whole team (``"team"``), so a robot
    that relays or makes room is paid for the others' progress. ``c = disconnect_penalty``
    (a finite number >= 0, default 0) applies when the global LOS graph or the robot's
    subgroup LOS graph is disconnected after the step. ``progress_reward`` (>= 0, default 1)
    weighs the progress term: 0 leaves only the arrival terms below, so a step that backs off
    to let others through (a deadlock escape) costs nothing. Two terms pay for arriving (both 0 by
    default): ``region_reward`` per robot and step within
    :data:`~mlccst_env.world.success.SUCCESS_TOL` of its task region (the circle, or the
    rendezvous subgroup's packed disc: :meth:`region_distances`), and ``success_reward`` to
    every robot on each step the whole team is (team success, the evaluation's definition).

    ## Starting State

    Drawn by ``scenario.sample_positions`` from the generator made in ``reset(seed=...)``:
    collision-free with margins, inside the workspace, LOS connected globally and within every
    subgroup. Headings (unicycle) are uniform in [-pi, pi). Circle slots are assigned once per
    episode from the start positions (``slots="holdable"``: the even spread when the team
    can hold it LOS connected, else the nearest layout it can; ``"even"``: v1's).

    ## Episode End

    No termination. Truncation for every agent after ``max_cycles`` steps (default 1500, the
    paper's horizon), after which ``agents`` is empty (the last step's dicts still hold every
    agent, as ``pettingzoo.test.max_cycles_test`` asks).

    ## Info

    ``infos[agent]``: ``connected``, ``lambda2`` (global LOS graph), ``subgroup_connected``,
    ``subgroup_lambda2`` (the agent's subgroup), ``all_subgroups_connected``,
    ``min_robot_distance``, ``min_obstacle_distance`` (team, exact), ``target_distance``
    (own, to the slot or site), ``task_distance`` (own, to the task region), ``subgroup``,
    ``step``, and ``cost`` (the safe-RL convention, ``infos[agent]["cost"]``, a float: 1 if
    this robot collides - closer than r_safe to a robot or r_obs to an obstacle - plus 1 if
    the global or its subgroup's LOS graph is disconnected; ``MLCCSTShield`` adds 1 when it
    corrected the robot's command, so behind the shield, where collisions and disconnections
    do not happen, the cost is the correction indicator). Plain Python scalars (bool, int,
    float), the same keys for every agent at reset and at every step, deterministic (nothing
    wall-clock), so TorchRL's ``PettingZooWrapper`` specs them. ``MLCCSTShield`` adds its
    flat ``shield_*`` keys.

    ## Arguments

    - ``scenario="paper"``: built-in name, TOML path, or a Scenario; ``"random:SEED"`` the
      generated map SEED (:func:`mlccst_env.scenarios.generate`); ``"random"`` (or a
      :class:`~mlccst_env.scenarios.MapGenerator`, or a TOML file with a ``[generator]``
      table without ``seed``) a new generated map at every reset: ``reset(seed=S)`` plays map
      S, an unseeded reset a map whose seed the env's generator draws (``map_seed``). Every
      map of a generator has the same N, M and workspace, so the spaces do not change.
    - ``num_robots=None``: override the robot count (split evenly over the subgroups).
    - ``dynamics="single_integrator"`` or ``"unicycle"``.
    - ``max_cycles=1500``: episode length (``max_steps=`` is its deprecated alias).
    - ``action_scale="unit"``: ``[-1, 1]`` actions times ``u_max``; ``"velocity"``: m/s.
    - ``render_mode=None`` (``"human"``, ``"rgb_array"``).
    - ``neighbours=6`` (K), ``obstacle_points=4`` (K_o), ``held_edges=0`` (H) and
      ``correction=False``: the two shield-feedback blocks (``docs/training.md`` measures them);
      ``own_neighbours=0`` (K_s), ``other_neighbours=0`` (K_x): per-subgroup neighbour blocks
      (a size-independent view); ``scripted=False``: the scripted command block.
    - ``slots="holdable"`` (or v1's ``"even"``), ``reward="task"`` (or v1's ``"slot"``),
      ``team_reward=0.0``, ``team_reward_scope="subgroup"`` (or ``"team"``).
    - ``nominal="task"``: the controller behind the scripted block and the sub-goal actions,
      the plain :class:`~mlccst_env.agents.TaskPolicy` or ``"escape"``
      (:class:`~mlccst_env.agents.EscapePolicy`, which leaves the shield's deadlocks).
    - ``action_mode="command"``: an action is the velocity command (above); ``"subgoal"``:
      an action moves the nominal controller's target and next waypoint by
      ``subgoal_range`` (m, default 0.25) times the clipped action, and the robot is
      commanded by the nominal law toward the moved point (action 0 = the nominal command
      exactly), so a policy chooses *where* to go, not how fast.
    - ``time_left=False``, ``in_region=False``, ``progress_clock=False``: the episode
      observation blocks above; ``region_reward=0.0``, ``success_reward=0.0``: the arrival
      terms of the reward; ``progress_reward=1.0``: the progress term's weight.
    - ``hold_in_region=False``: ``True`` commands every robot that is within
      :data:`~mlccst_env.world.success.SUCCESS_TOL` of its task region (the 1 cm of team
      success) by the nominal controller, whatever its action (a residual's or a sub-goal's
      correction applies only to the robots still on their way): a learned correction cannot
      hover an arrived robot just outside the tolerance; ``hold_fade=0.0`` (m): with it > 0
      the correction also fades linearly to zero over the last ``hold_fade`` m before the
      region (:func:`mlccst_env.envs.actions.through_nominal`). ``hold_escape=False``:
      ``True`` (with ``nominal="escape"``) commands every robot by the nominal controller
      while it escapes a stall, whatever the actions (the correction cannot hold a team in
      the deadlock the escape is moving it out of). ``escape_trigger=False``: ``True``
      (with ``nominal="escape"``) gives every action a third entry, the robot's vote to
      start the escape now: when the team's mean vote (clipped to the box) is above 0 the
      controller is asked for an escape (:meth:`~mlccst_env.agents.EscapePolicy.request`),
      which starts on the next step if the team has stalled for its ``trigger_window`` (20
      steps) instead of the 60 it waits for on its own; the first two entries are the
      action as without the option. The votes act only where the controller's plan is
      used: sub-goal actions, a hold, or the scripted block a residual adds to (else
      :class:`~mlccst_env.errors.ConfigError`).
    - ``params=None``: dict of :class:`~mlccst_env.world.WorldLimits` overrides (``r_comm``,
      ``r_safe``, ``r_obs``, ``r_wall``, ``u_max``, ``dt``, ``spacing``; unknown key ->
      :class:`~mlccst_env.errors.ConfigError`). The filter's knobs go to the shield wrapper.
    - ``disconnect_penalty=0.0``.
    - ``info_level="full"``: ``"basic"`` skips the lambda_2 eigenvalue problems (about 40 %
      of the compiled team step at N = 8): the ``lambda2`` and ``subgroup_lambda2`` infos
      are NaN; observations, rewards and every other info are the same.

    Attributes for wrappers: ``world``, ``scenario``, ``limits``, ``obs_layout``,
    ``action_scale``, ``max_cycles`` and ``enforced_edges`` (None or (E, 2) int array, drawn
    bold red); :meth:`subgroup_map` (agents by subgroup, e.g. a TorchRL ``group_map``).

    ## Version History

    - v2 (0.3.0, options only, the defaults unchanged): ``nominal``, ``action_mode=
      "subgoal"``, the ``time_left`` / ``in_region`` / ``progress_clock`` blocks, the
      ``region_reward`` / ``success_reward`` terms, the ``progress_reward`` weight,
      ``hold_in_region``, ``hold_fade``, ``hold_escape``, ``escape_trigger``.
    - v2: the reward is progress toward the task region (the metric D_ave), not toward the
      slot; circle slots form a configuration the team can hold LOS connected (v1's even
      slots were not: at N = 8 on ``paper`` antipodal slots are exactly r_comm apart);
      ``task_distance`` in the infos; the optional subgroup-neighbour and scripted-command
      observation blocks and the team reward term. ``los_coordination_v1`` still builds v1
      (``slots="even", reward="slot"``) and warns.
    - v1: actions in ``[-1, 1]`` scaled by ``u_max`` (``action_scale="unit"``); the unicycle
      map ``v = u . h`` (the body moves exactly ``dt (u . h) h``); ``max_cycles`` is the
      episode-length keyword; one action / observation space object per agent.
    - v0: initial version (m/s actions; ``los_coordination_v0`` still builds it, with the v1
      unicycle map, and warns).
    """

    metadata: dict[str, Any] = {
        "name": "los_coordination_v2",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
        "is_parallelizable": True,
    }

    def __init__(self, scenario: str | Scenario = "paper", num_robots: int | None = None,
                 dynamics: str = "single_integrator", max_cycles: int | None = None,
                 render_mode: str | None = None, neighbours: int = 6, obstacle_points: int = 4,
                 params: dict | None = None, disconnect_penalty: float = 0.0,
                 action_scale: str = "unit", max_steps: int | None = None,
                 held_edges: int = 0, correction: bool = False, own_neighbours: int = 0,
                 other_neighbours: int = 0, scripted: bool = False, slots: str = "holdable",
                 reward: str = "task", team_reward: float = 0.0,
                 team_reward_scope: str = "subgroup", nominal: str = "task",
                 action_mode: str = "command", subgoal_range: float = 0.25,
                 time_left: bool = False, in_region: bool = False,
                 progress_clock: bool = False, region_reward: float = 0.0,
                 success_reward: float = 0.0, progress_reward: float = 1.0,
                 hold_in_region: bool = False, hold_fade: float = 0.0,
                 hold_escape: bool = False, escape_trigger: bool = False,
                 info_level: str = "full"):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be one of {self.metadata['render_modes']} or "
                              f"None, got {render_mode!r}")
        max_cycles = V.renamed("los_coordination", "max_cycles", max_cycles, "max_steps",
                               max_steps, 1500)
        V.integer("", "max_cycles", max_cycles, low=1)
        self.action_scale = A.check_action_scale(action_scale)
        V.number("", "disconnect_penalty", disconnect_penalty, low=0.0)
        for key, v in (("neighbours", neighbours), ("obstacle_points", obstacle_points),
                       ("held_edges", held_edges), ("own_neighbours", own_neighbours),
                       ("other_neighbours", other_neighbours)):
            if not (V.is_int(v) and v >= 0):  # not a bool: neighbours=True is a mistake
                raise ConfigError(f"{key} must be an int >= 0, got {v!r}")
        V.boolean("", "correction", correction)
        V.boolean("", "scripted", scripted)
        for key, v in (("time_left", time_left), ("in_region", in_region),
                       ("progress_clock", progress_clock)):
            V.boolean("", key, v)
        self.nominal = V.choice("", "nominal", nominal, NOMINALS)
        self.action_mode = V.choice("", "action_mode", action_mode, ACTION_MODES)
        self.subgoal_range = V.number("", "subgoal_range", subgoal_range, low=0.0)
        self.region_reward = V.number("", "region_reward", region_reward, low=0.0)
        self.progress_reward = V.number("", "progress_reward", progress_reward, low=0.0)
        self.hold_in_region = V.boolean("", "hold_in_region", hold_in_region)
        self.hold_fade = V.number("", "hold_fade", hold_fade, low=0.0)
        if self.hold_fade and not self.hold_in_region:
            raise ConfigError("hold_fade shapes hold_in_region's hold: set hold_in_region=True")
        self.hold_escape = V.boolean("", "hold_escape", hold_escape)
        if self.hold_escape and self.nominal != "escape":
            raise ConfigError("hold_escape holds the escape controller's escapes: set "
                              "nominal='escape'")
        self.escape_trigger = V.boolean("", "escape_trigger", escape_trigger)
        #: entries of one robot's action: 2 (the command or sub-goal), 3 with the trigger
        self.action_dim = A.action_entries(self.escape_trigger, self.nominal, self.action_mode,
                                           bool(scripted or hold_in_region or hold_escape))
        self.success_reward = V.number("", "success_reward", success_reward, low=0.0)
        self.slots = V.choice("", "slots", slots, SLOT_LAYOUTS)
        self.info_level = V.choice("", "info_level", info_level, INFO_LEVELS)
        self.reward_kind = V.choice("", "reward", reward, REWARDS)
        self.team_reward = V.number("", "team_reward", team_reward, low=0.0, high=1.0)
        self.team_reward_scope = V.choice("", "team_reward_scope", team_reward_scope,
                                          TEAM_SCOPES)
        if params is not None and not isinstance(params, dict):
            raise ConfigError(f"params must be a dict of world-limit overrides, got {params!r}")
        if dynamics not in DYNAMICS:
            raise ConfigError(f"dynamics must be one of {', '.join(DYNAMICS)}, got {dynamics!r}")
        source = scenario_source(scenario, num_robots, **(params or {}))
        #: the map generator of ``scenario="random"`` (a new map per episode), else None
        self.maps: MapGenerator | None = source if isinstance(source, MapGenerator) else None
        #: the seed of the current map (``scenario="random"``; map 0 before the first reset)
        self.map_seed: int | None = None
        #: maps made ahead in worker processes (:class:`~mlccst_env.scenarios.prefetch.
        #: MapPrefetcher`, which a batched env sets), else None: each reset makes its own
        self.prefetch: MapPrefetcher | None = None
        if self.maps is not None:
            self.map_seed, source = 0, self.maps.generate(0)
        self.scenario: Scenario = source  # type: ignore[assignment]
        self.limits = self.scenario.limits
        self._velocity_map = A.velocity_map(self.limits.u_max, self.action_scale)
        self.dynamics_name = dynamics
        self.max_cycles = int(max_cycles)
        self.render_mode = render_mode
        self.disconnect_penalty = float(disconnect_penalty)
        n = self.scenario.num_robots
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._group_list = [int(g) for g in self.scenario.groups]
        self.agents: list[str] = []
        self.obs_layout = ObservationLayout(self.scenario.num_subgroups, int(neighbours),
                                            int(obstacle_points), int(held_edges),
                                            bool(correction), int(own_neighbours),
                                            int(other_neighbours), bool(scripted),
                                            bool(time_left), bool(in_region),
                                            bool(progress_clock))
        #: the nominal controller of the scripted block, the sub-goal actions and the
        #: progress clock's escape flag (None when nothing needs it)
        self._scripted_policy: TaskPolicy | None = None
        self._make_nominal()
        bound = A.action_bound(self.limits.u_max, self.action_scale)
        low, high = self.obs_layout.bounds(self.scenario.workspace)
        ws = self.scenario.workspace
        span = float(np.max(ws[1] - ws[0]))
        s_low = np.concatenate([np.tile(ws[0], n), np.full(4 * n, -span)]).astype(np.float32)
        s_high = np.concatenate([np.tile(ws[1], n), np.full(4 * n, span)]).astype(np.float32)
        self.state_space = spaces.Box(s_low, s_high, dtype=np.float32)
        # one object per agent: seeding one agent's space must not reseed the others
        self.observation_spaces = {a: spaces.Box(low, high, dtype=np.float32)
                                   for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-bound, bound, (self.action_dim,), np.float32)
                              for a in self.possible_agents}
        self.world: World | None = None
        self.enforced_edges: np.ndarray | None = None
        self.shield_correction: np.ndarray | None = None
        self._rng: np.random.Generator | None = None
        self._renderer: Renderer | None = None
        self._other_renderers: dict[str, Renderer] = {}
        self._obs: np.ndarray | None = None
        self._plan: tuple | None = None  # (step, world, the nominal's plan) of one state
        self._regions: tuple | None = None  # (scenario, success regions)

    # ------------------------------------------------------------------ spaces
    def _require_world(self, call: str) -> World:
        """The current episode's world; :class:`InputError` naming ``call`` before reset()."""
        if self.world is None:
            raise InputError(f"{call} called before reset()")
        return self.world

    def _check_agent(self, agent) -> int:
        return A.agent_index(self._index, agent)

    @property
    def num_agents_max(self) -> int:
        return len(self.possible_agents)

    @property
    def max_steps(self) -> int:
        """Deprecated name of :attr:`max_cycles`."""
        import warnings

        warnings.warn("max_steps is deprecated, use max_cycles", DeprecationWarning,
                      stacklevel=2)
        return self.max_cycles

    def observation_space(self, agent):
        """The agent's own observation Box (equal for all agents, one object each)."""
        self._check_agent(agent)
        return self.observation_spaces[agent]

    def action_space(self, agent):
        """The agent's own action Box (equal for all agents, one object each)."""
        self._check_agent(agent)
        return self.action_spaces[agent]

    def subgroup_map(self, prefix: str = "subgroup") -> dict[str, list[str]]:
        """Agents by subgroup, ``{"subgroup_0": ["robot_0", ...], ...}`` (known before reset;
        pass it as TorchRL's ``PettingZooWrapper(group_map=...)``)."""
        out: dict[str, list[str]] = {}
        for a, g in zip(self.possible_agents, self.scenario.groups, strict=True):
            out.setdefault(f"{prefix}_{int(g)}", []).append(a)
        return out

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; a seed (an integer >= 0) makes a new generator, no seed continues
        the current one. With ``scenario="random"`` the episode is on a new map: map ``seed``
        (``"random:SEED"``), or without a seed one whose seed the generator draws.
        ``options`` are accepted and not read: the env has no reset options (starts, maps and
        sizes are set when it is built), and PettingZoo's ``api_test`` requires an env to
        take an options dict it does not know."""
        seed = V.seed("reset()", seed)
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        return self._reset_world(self._rng, map_seed=seed)

    def _use_map(self, seed: int) -> None:
        """Make map ``seed`` of :attr:`maps` the scenario (the renderers and the scripted
        command follow it; the spaces do not depend on it)."""
        if self.maps is None or seed == self.map_seed:
            return
        self.scenario = take_or_generate(self.prefetch, self.maps, seed)
        self.map_seed = seed
        self.close()  # the renderers draw one scenario's obstacles
        self._make_nominal()

    def _reset_world(self, rng: np.random.Generator, map_seed: int | None = None):
        if self.maps is not None:
            self._use_map(int(rng.integers(2**63 - 1)) if map_seed is None else map_seed)
        w = self.world = World.from_scenario(self.scenario, rng, self.dynamics_name, self.slots)
        if self.prefetch is not None and self.maps is not None:  # the next reset's map
            self.prefetch.ahead(next_map_seed(rng))
        w.with_lambda2 = self.info_level == "full"
        self.agents = list(self.possible_agents)
        self.enforced_edges = None
        self.shield_correction = None
        self._plan = None
        self._clock = [w.mean_task_distance(), 0]  # best D_ave, its step
        obs = self._observe(w)  # caches the target distances too
        self._prev = self._distances(w)
        infos = self._infos(w)
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def _observe(self, w: World) -> dict:
        obs = self._observe_array(w)
        return dict(zip(self.possible_agents, obs, strict=True))  # row views, no copies

    def _observe_array(self, w: World) -> np.ndarray:
        """Observations (N, dim) float32 of ``w`` (kept as the env's last observation)."""
        obs = self._obs = build_observations(w, self.obs_layout, self.enforced_edges,
                                             self.shield_correction, self._scripted_command,
                                             self._episode_blocks)
        return obs

    def region_distances(self) -> np.ndarray:
        """Distance (N,) of each robot to the task region team success asks for
        (:func:`mlccst_env.world.success.region_distances`: a circle, or a rendezvous subgroup's
        packed disc); a robot within :data:`~mlccst_env.world.success.SUCCESS_TOL` is in it."""
        from ..world.success import success_regions

        w = self._require_world("region_distances()")
        if self._regions is None or self._regions[0] is not self.scenario:
            self._regions = (self.scenario, success_regions(self.scenario))
        return w.region_distances(self._regions[1])

    def _episode_blocks(self) -> dict:
        """The observation blocks the env fills from its episode state
        (:func:`.episode.episode_blocks`)."""
        return episode_blocks(self)

    def _make_nominal(self) -> None:
        """(Re)build the nominal controller for the current scenario where an option needs it
        (the scripted block, sub-goal actions, the progress clock with ``nominal="escape"``)."""
        needed = (self.obs_layout.scripted or self.actions_through_nominal
                  or (self.obs_layout.progress_clock and self.nominal == "escape"))
        if not needed:
            self._scripted_policy = None
            return
        from ..agents import EscapePolicy, TaskPolicy

        cls = EscapePolicy if self.nominal == "escape" else TaskPolicy
        self._scripted_policy = cls(self.scenario, self.obs_layout,
                                    action_scale=self.action_scale)

    def _nominal_plan(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The nominal controller's ``(targets, waypoints)`` of the current state, computed
        once per state (the escape controller advances its stall history when asked)."""
        policy = self._scripted_policy
        if policy is None:
            return None
        w = self._require_world("observe")
        if self._plan is None or self._plan[0] != w.steps or self._plan[1] is not w:
            self._plan = (w.steps, w, policy.plan(w))
        return self._plan[2]

    def _scripted_command(self) -> np.ndarray:
        """The nominal command (N, 2) m/s in the current state (``scripted=True``)."""
        policy = self._scripted_policy
        plan = self._nominal_plan()
        if policy is None or plan is None:  # pragma: no cover - only with the block
            raise ConfigError("the env was built without scripted=True")
        return policy.command(self._require_world("observe"), *plan)

    @property
    def scripted_command(self) -> np.ndarray | None:
        """The scripted command (N, 2) m/s the last observation holds (``scripted=True``), as
        an env action (``velocity / u_max`` for unit actions); ``None`` without the block."""
        if not self.obs_layout.scripted or self._obs is None:
            return None
        return self._obs[:, self.obs_layout.slice("scripted")]

    def _distances(self, w: World) -> np.ndarray:
        """What the progress reward measures (N,): the distance to the task region
        (``reward="task"``) or to the own target (``"slot"``, v1)."""
        return w.task_distances() if self.reward_kind == "task" else w.target_distances()

    def _progress(self, w: World) -> np.ndarray:
        """Per-robot progress reward (N,) of the step just taken (class docstring)."""
        d = self._distances(w)
        p = (self._prev - d) / (self.limits.dt * self.limits.u_max)
        self._prev = d
        if self.progress_reward != 1.0:
            p = self.progress_reward * p
        wt = self.team_reward
        if wt:
            if self.team_reward_scope == "team":
                shared = np.full_like(p, p.mean())
            else:
                g, m = w.groups, self.scenario.num_subgroups
                shared = (np.bincount(g, weights=p, minlength=m)
                          / np.bincount(g, minlength=m))[g]
            p = (1.0 - wt) * p + wt * shared
        return p

    def _team_info(self, w: World) -> dict:
        """The infos every robot shares (class docstring, Info)."""
        c = w.connectivity()
        return {
            "connected": c.connected,
            "lambda2": c.lambda2,
            "all_subgroups_connected": all(c.subgroup_connected),
            "min_robot_distance": c.min_robot_distance,
            "min_obstacle_distance": c.min_obstacle_distance,
            "step": int(w.steps),
        }

    def robot_info_arrays(self) -> dict[str, np.ndarray]:
        """The per-robot infos of the current state as arrays (N,) (class docstring, Info):
        what :meth:`step` puts into each agent's dict, for array consumers (batched envs)."""
        w = self._require_world("infos")
        c = w.connectivity()
        groups = w.groups
        return {"subgroup": groups,
                "subgroup_connected": np.asarray(c.subgroup_connected)[groups],
                "subgroup_lambda2": np.asarray(c.subgroup_lambda2)[groups],
                "target_distance": w.target_distances(), "task_distance": w.task_distances(),
                "cost": self._costs(w, c)}

    def _infos(self, w: World) -> dict:
        base = self._team_info(w)
        per = self.robot_info_arrays()
        out = {}
        for a, g, ok, lam, d, t, k in zip(
                self.possible_agents, self._group_list, per["subgroup_connected"].tolist(),
                per["subgroup_lambda2"].tolist(), per["target_distance"].tolist(),
                per["task_distance"].tolist(), per["cost"].tolist(), strict=True):
            info = base.copy()  # cheaper than dict(base, **...) for 8-64 agents
            info["subgroup"] = g
            info["subgroup_connected"] = ok
            info["subgroup_lambda2"] = lam
            info["target_distance"] = d
            info["task_distance"] = t
            info["cost"] = k
            out[a] = info
        return out

    def _costs(self, w: World, c) -> np.ndarray:
        """Per-robot safe-RL cost (N,) of the state (class docstring, Info): 1 if the robot
        collides (closer than r_safe to another robot, r_obs to an obstacle) plus 1 if the
        global or its subgroup's LOS graph is disconnected. The per-robot collision test runs
        only when the team's minimum distances show one."""
        sub_ok = np.asarray(c.subgroup_connected)[w.groups]
        cost = (~(sub_ok & c.connected)).astype(float)
        if is_collision(c.min_robot_distance, c.min_obstacle_distance, self.limits):
            cost += collided_robots(w.bodies, self.scenario.obstacles, self.limits)
        return cost

    def actions_to_array(self, actions: dict) -> np.ndarray:
        """Validate an action dict and return the joint velocity (N, 2) float64 in m/s it
        commands (:func:`mlccst_env.envs.actions.to_velocity`)."""
        return self.action_array_to_velocity(A.from_dict(actions, self._index,
                                                         self.action_dim))

    def action_array_to_velocity(self, a: np.ndarray) -> np.ndarray:
        """The joint velocity (N, 2) float64 m/s that the validated action array ``a``
        (N, :attr:`action_dim`) float64 commands: the action clipped to its box and scaled
        by u_max, the speed saturated (``action_mode="command"``, :func:`mlccst_env.envs.
        actions.to_velocity`), or (``"subgoal"``) the nominal controller's command toward
        its target and waypoint moved by ``subgoal_range`` times the clipped action. With
        ``escape_trigger`` the third column is the team's vote for an escape (class
        docstring)."""
        if not self.actions_through_nominal:
            # A.to_velocity on an (N, 2) float64 array: the compiled map, its arguments kept
            return _kernels().clip_saturate(a, *self._velocity_map)
        plan = self._nominal_plan()
        if plan is None or self._scripted_policy is None:  # pragma: no cover - built with it
            raise ConfigError("sub-goal actions and hold_in_region need the nominal controller")
        return A.through_nominal(self, a, plan)

    @property
    def actions_through_nominal(self) -> bool:
        """Whether an action's command goes through the nominal controller (sub-goal
        actions, ``hold_in_region``, ``hold_escape``), not the plain clip and scale."""
        return (self.action_mode != "command" or self.hold_in_region or self.hold_escape
                or self.escape_trigger)

    def velocity_to_action(self, u: np.ndarray) -> dict:
        """The action dict ``{agent: (action_dim,) float64}`` that commands the joint velocity
        ``u`` (N, 2) in m/s (saturated to the speed limit): what :meth:`step` takes (with
        ``escape_trigger`` each action ends in a vote of -1: no escape asked for)."""
        if isinstance(u, dict):
            raise InputError("velocity_to_action takes the joint velocity as an (N, 2) array, "
                             "not a dict")
        u = as_points(u, "joint velocity", len(self.possible_agents))
        a = A.with_no_vote(self, A.velocity_to_action(u, self.limits.u_max, self.action_scale))
        return {agent: a[i] for i, agent in enumerate(self.possible_agents)}

    def check_can_step(self) -> World:
        """The world a step would advance; :class:`InputError` before ``reset()`` or after the
        episode ended (wrappers call it before doing any work of their own)."""
        world = self._require_world("step()")
        if not self.agents:
            raise InputError("the episode is over (truncated); call reset()")
        return world

    def step(self, actions: dict):
        """Apply a dict of actions (class docstring); returns PettingZoo's five dicts."""
        self.check_can_step()
        return self._step_array(self.actions_to_array(actions))

    def advance(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """One step on arrays: apply the joint velocity ``u`` (N, 2) m/s (float64, finite,
        already validated: :meth:`actions_to_array` or the shield), return ``(observations
        (N, dim) float32, rewards (N,) float64, truncated)``. :meth:`step` wraps it in
        PettingZoo's dicts; array consumers (a batched env) call it directly, with
        :meth:`robot_info_arrays` for the infos."""
        w = self._require_world("step()")
        w.step(u, checked=True)
        # first: one compiled call fills the observations and caches the LOS graph,
        # connectivity and target distances the reward and infos read (World.observe)
        if self.obs_layout.progress_clock:
            tick_clock(self, w)
        obs = self._observe_array(w)
        reward = self._progress(w)
        if self.region_reward or self.success_reward:
            from ..world.success import SUCCESS_TOL

            inside = self.region_distances() <= SUCCESS_TOL
            reward = reward + self.region_reward * inside + self.success_reward * inside.all()
        if self.disconnect_penalty:
            c = w.connectivity()
            sub_ok = np.asarray(c.subgroup_connected)[w.groups]
            reward = reward - self.disconnect_penalty * ~(sub_ok & c.connected)
        trunc = w.steps >= self.max_cycles
        if trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, reward, trunc

    def _step_array(self, u: np.ndarray):
        obs, reward, trunc = self.advance(u)
        infos = self._infos(self._require_world("step()"))
        agents = self.possible_agents
        rewards = dict(zip(agents, reward.tolist(), strict=True))
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, trunc)
        return dict(zip(agents, obs, strict=True)), rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state (6N,) float32 (class docstring)."""
        w = self._require_world("state()")
        x = w.positions
        return np.concatenate([x.ravel(), (w.targets - x).ravel(),
                               (w.waypoints() - x).ravel()]).astype(np.float32)

    # ------------------------------------------------------------------ rendering
    def render(self, mode: str | None = None):
        """A frame (``rgb_array``) or a window update (``human``) of the current state, in
        ``mode`` (default: the env's ``render_mode``; the frameworks that pass the mode, as
        RLlib does, get it checked against :attr:`metadata` ``render_modes``)."""
        if mode is not None and mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render mode must be one of {self.metadata['render_modes']}, "
                              f"got {mode!r}")
        if mode is not None and mode != self.render_mode:
            return self._render_as(mode)
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' "
                        "or 'human' to the constructor")
            return None
        world = self._require_world("render()")
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self.scenario, human=self.render_mode == "human")
        if self.render_mode == "rgb_array":
            return self._renderer.frame(world, self.enforced_edges)
        self._renderer.show(world, self.enforced_edges, fps=self.metadata["render_fps"])
        return None

    def _render_as(self, mode: str):
        """:meth:`render` in another mode than the env's own, on a renderer of that mode."""
        world = self._require_world("render()")
        r = self._other_renderers.get(mode)
        if r is None:
            from .rendering import Renderer

            r = self._other_renderers[mode] = Renderer(self.scenario, human=mode == "human")
        if mode == "rgb_array":
            return r.frame(world, self.enforced_edges)
        r.show(world, self.enforced_edges, fps=self.metadata["render_fps"])
        return None

    def close(self):
        for r in self._other_renderers.values():
            r.close()
        self._other_renderers = {}
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
