"""Typed, validated configuration of one PPO training run (:class:`TrainConfig`).

``train_summary.json`` stores :meth:`TrainConfig.to_dict` under ``"config"``;
:meth:`TrainConfig.from_dict` rebuilds it (an unknown key is an error), which is how
``train.py --eval`` and :func:`mlccst_env.training.load_trained` rebuild the env a model was
trained in.
"""

from __future__ import annotations

from dataclasses import InitVar, dataclass, field
from typing import Any

from .. import validation as V
from ..errors import ConfigError
from ..shield.params import METHODS, split_params
from ..world.dynamics import DYNAMICS

__all__ = ["BACKENDS", "CRITICS", "ENV_VERSIONS", "LEARN_FROM", "RLLIB_POLICIES",
           "TEAM_SCOPES", "TrainConfig"]

LEARN_FROM = ("nominal", "applied")
#: PPO implementations a run can train with (:func:`mlccst_env.training.train`)
BACKENDS = ("sb3", "rllib", "torchrl")
#: the torchrl backend's critics: centralised on the env's state (MAPPO) or on the robot's
#: own observation (IPPO)
CRITICS = ("mappo", "ippo")
#: how the RLlib backend maps robots to policies (its run option, not a TrainConfig field)
RLLIB_POLICIES = ("shared", "subgroup")
#: ``los_coordination`` versions a run can train on (1: v1's even slots and slot reward)
ENV_VERSIONS = (1, 2)
TEAM_SCOPES = ("subgroup", "team")


@dataclass(frozen=True)
class TrainConfig(V.ConfigMixin):
    """One PPO run with one policy shared by all robots (each robot is one vec-env slot).

    Environment:

    :param scenario: built-in scenario name (``"paper"``) or a TOML file path.
    :param num_robots: team size N (``None``: the scenario's own count, 40 for ``paper``); at
        least one robot per subgroup (N >= 4 for ``paper`` and ``scale``).
    :param dynamics: ``"single_integrator"`` or ``"unicycle"``.
    :param max_cycles: episode length in control steps (short episodes, 200-400, learn faster:
        more start states per timestep and a shorter credit-assignment horizon). The old name
        ``max_steps`` is accepted (constructor and :meth:`from_dict`, so old
        ``train_summary.json`` files load) with a ``DeprecationWarning``.
    :param shield: ``"mlccst"``, ``"fixed"``, ``"mccst"`` or ``"none"`` (the filter in the loop
        during training *and* evaluation).
    :param learn_from: ``"nominal"`` (default: PPO stores the action the policy sampled; the
        shield is part of the environment) or ``"applied"`` (the filtered action replaces it in
        the rollout buffer, with its log-probability recomputed). See ``docs/training.md``.
    :param correction_penalty: weight c of the reward term ``-c |u_i - u_hat_i|^2 / u_max^2``
        on each robot's own correction (0 = off).
    :param intervention_penalty: weight b of the reward term ``-b`` on each step the shield
        corrected the robot's own command (0 = off; :class:`~mlccst_env.wrappers.MLCCSTShield`).
    :param observe_correction: the observation carries the shield's last change of the
        robot's own command (``los_coordination`` ``correction=True``, 2 more inputs).
    :param penalty_ramp: fraction of ``timesteps`` over which both penalties grow linearly
        from 0 to their values (0 = full weight from the start); needs in-process copies.
    :param held_edges: H, the observation's block of the robot's H tightest held tree edges
        (``los_coordination`` ``held_edges``; 0 = the default 52-d observation, 3 for the
        shipped policy). Stored with the run, so evaluation builds the same observation.
    :param disconnect_penalty: the env's penalty when the LOS graph is disconnected.
    :param env_version: the ``los_coordination`` version (2, the default; 1 builds v1's task,
        even circle slots and the slot reward: what runs saved before v2 were trained on, so
        :meth:`from_dict` of a config without this key gives 1).
    :param residual: residual policy learning: the env action is the scripted
        :class:`~mlccst_env.agents.TaskPolicy` command plus the policy's output, whose last
        layer starts at zero (so training starts from the scripted policy); the scripted
        command is part of the observation (``scripted=True``). Stored with the run, so
        :class:`~mlccst_env.training.TrainedPolicy` adds it at evaluation too.
    :param neighbours, own_neighbours, other_neighbours: the observation's K nearest robots
        and its per-subgroup blocks (K_s own-subgroup, K_x other-subgroup nearest robots; both
        0 by default). ``neighbours=0, own_neighbours=3, other_neighbours=3`` is a view that
        does not change with the team size.
    :param team_reward: weight w in [0, 1] of the team term of the reward, the mean progress
        of the robot's subgroup or team (``team_reward_scope``), so relaying pays.
    :param episode_lengths: ``(lo, hi)``: each training episode's length drawn uniformly from
        [lo, hi] steps (per copy, from its own seed), so the policy also learns to hold its
        end position; empty: every episode is ``max_cycles`` long. Evaluation uses
        ``max_cycles``.
    :param cost_limit: target fraction of corrected robot-steps (the shield changed the
        robot's own command) held by a PID Lagrange multiplier (Stooke, Achiam and Abbeel,
        ICML 2020): after each rollout ``lambda = max(0, K_p e + I + K_d de)`` with
        ``e`` the rollout's corrected fraction minus the limit and ``I = max(0, I + K_i e)``;
        the reward pays ``-lambda`` per corrected step (the ``intervention_penalty`` term,
        set by the multiplier instead of by hand; so ``intervention_penalty`` and
        ``penalty_ramp`` must stay 0). ``None``: off.
    :param lagrangian_gains: ``(K_p, K_i, K_d)`` of the multiplier.
    :param mixed_sizes: team sizes of the env copies, cycled over the copies (``(8, 16)``
        with ``n_envs=2``: one copy of each), so one shared policy trains on several sizes;
        empty: every copy has ``num_robots``. In-process copies only.
    :param params: world-limit overrides (given to the env) and shield knobs (given to the
        shield) in one mapping, as for :class:`~mlccst_env.experiments.RolloutConfig`.
    :param nominal: the controller behind the scripted block (``residual``) and the
        sub-goal actions: ``"task"`` (the plain :class:`~mlccst_env.agents.TaskPolicy`) or
        ``"escape"`` (:class:`~mlccst_env.agents.EscapePolicy`).
    :param action_mode: ``"command"`` (the action is the velocity command) or
        ``"subgoal"`` (the action moves the nominal controller's target and waypoint by
        ``subgoal_range`` m times the action; the policy's last layer starts at zero, so
        training starts from the nominal controller itself). Not with ``residual``.
    :param subgoal_range: the largest sub-goal offset (m).
    :param time_left, in_region, progress_clock: the episode observation blocks of
        ``los_coordination`` (the share of the episode left; the own in-region flag and the
        team's share in its regions; the steps since the team last made progress and the
        nominal controller's escape flag).
    :param region_reward: the reward per robot and step in its task region (within 1 cm).
    :param success_reward: the reward to every robot on each step the whole team is in its
        regions (team success).
    :param progress_reward: the weight of the progress term (1; 0: only the arrival terms
        and penalties).
    :param hold_in_region: a robot within its task region is commanded by the nominal
        controller, whatever the policy's action (``los_coordination``'s option).
    :param hold_fade: with ``hold_in_region``, the policy's correction fades linearly to
        zero over the last ``hold_fade`` m before the region.
    :param hold_escape: with ``nominal="escape"``, every robot is commanded by the escape
        controller while it escapes a stall, whatever the policy's action.
    :param escape_trigger: with ``nominal="escape"``, each robot's action gets a third
        entry, its vote to start the escape now (``los_coordination``'s option: the team's
        mean vote above 0 starts it after a 20-step stall instead of the controller's 60).
        Backend ``"torchrl"`` only.
    :param map_workers: with ``scenario="random"`` and backend ``"torchrl"``, worker
        processes that make each env copy's next generated map while the copies step (the
        same maps; ``mlccst_env.torchrl.LOSCoordinationEnv(map_workers=...)``). A run
        setting, not an env option: the trained policy does not depend on it.
    :param trigger_init: with ``escape_trigger``, the vote's mean starts here (the action
        layer's bias; its weights start at zero with a residual or sub-goal actions, so the
        vote is this constant at first): 0 is a coin flip per stalled step under
        the sampling noise, -0.5 the escape controller's own timing until the policy learns
        to call an escape sooner.
    :param trigger_log_std_init: with ``escape_trigger``, the vote's initial log standard
        deviation (None: ``log_std_init``), the exploration around ``trigger_init``.

    Run:

    :param timesteps: total PPO timesteps = robot-steps (one env step of N robots in n_envs
        envs counts N * n_envs).
    :param seed: seed of PPO (torch, numpy) and of the envs (env k gets ``seed + k``).
    :param n_envs: number of env copies concatenated into one vec env (N * n_envs slots).
    :param num_cpus: worker processes for the env copies (0 or 1: in-process; see
        ``docs/training.md`` for when subprocesses pay).
    :param torch_threads: ``torch.set_num_threads`` (1 is fastest for this small MLP on 2 cores
        and makes runs bit-reproducible).
    :param checkpoint_freq: save a checkpoint every this many timesteps (0: none).
    :param progress: show a progress bar.
    :param backend: the PPO implementation: ``"sb3"`` (Stable-Baselines3, the default; a
        config saved before this field existed loads as ``"sb3"``) or ``"rllib"`` (RLlib's
        PPO on Ray, :mod:`~mlccst_env.training.rllib_backend`: the same env, PPO settings and
        run directory; ``n_envs`` copies per env runner). The ``rllib`` backend has no SB3
        callbacks, so ``learn_from="applied"``, ``penalty_ramp``, ``cost_limit`` and
        ``mixed_sizes`` are ``sb3`` only, and its env copies run in Ray env runners instead
        of ``num_cpus`` worker processes. ``"torchrl"``: MAPPO / IPPO from TorchRL's pieces
        on the batched :class:`mlccst_env.torchrl.LOSCoordinationEnv`
        (:mod:`~mlccst_env.training.torchrl_backend`; ``n_envs`` is the env's batch size B;
        ``cost_limit`` is supported, ``learn_from="applied"``, ``penalty_ramp``,
        ``mixed_sizes`` and ``num_cpus`` are not).
    :param critic: the torchrl backend's value function: ``"mappo"`` (the default: each
        robot's value is a shared MLP of its own observation and the env's global
        ``state()``, Yu et al.'s agent-specific global state) or ``"ippo"`` (of its own
        observation only). Other backends: ``"mappo"`` (unused).
    :param value_norm: the torchrl backend normalises the critic's target and prediction by
        a running PopArt estimate of the return's mean and scale (MAPPO's value
        normalisation). Other backends: ``True`` (unused).

    PPO (SB3 names; per-slot ``n_steps``, so one rollout is ``n_steps * N * n_envs``):

    :param n_steps, batch_size, n_epochs, learning_rate, gamma, gae_lambda, clip_range,
        ent_coef, vf_coef, max_grad_norm: as in :class:`stable_baselines3.PPO`.
    :param log_std_init: initial log standard deviation of the Gaussian policy, in action
        units. Actions are in [-1, 1] (times u_max m/s), so SB3's default 0 (std 1) would
        put about a third of the samples outside the box, where the env clips them (and most
        of the rest on a pushed-out speed), with a policy that cannot yet move on purpose;
        -0.7 gives std ~ 0.5 = half the speed limit, the same physical exploration (0.1 m/s)
        as v0's -2.3 on the +-0.2 m/s box (docs/training.md).
    :param net_arch: hidden layer sizes of the policy and value MLPs (separate networks).
    """

    config_kind = "training config"
    renamed_keys = {"max_steps": "max_cycles"}

    scenario: str = "paper"
    num_robots: int | None = 8
    dynamics: str = "single_integrator"
    max_cycles: int = 300
    shield: str = "mlccst"
    learn_from: str = "nominal"
    correction_penalty: float = 0.0
    intervention_penalty: float = 0.0
    held_edges: int = 0
    penalty_ramp: float = 0.0
    observe_correction: bool = False
    disconnect_penalty: float = 0.0
    env_version: int = 2
    residual: bool = False
    neighbours: int = 6
    own_neighbours: int = 0
    other_neighbours: int = 0
    team_reward: float = 0.0
    team_reward_scope: str = "subgroup"
    episode_lengths: tuple = ()
    cost_limit: float | None = None
    lagrangian_gains: tuple = (1.0, 0.05, 0.0)
    mixed_sizes: tuple = ()
    params: dict = field(default_factory=dict)
    nominal: str = "task"
    action_mode: str = "command"
    subgoal_range: float = 0.25
    time_left: bool = False
    in_region: bool = False
    progress_clock: bool = False
    region_reward: float = 0.0
    success_reward: float = 0.0
    progress_reward: float = 1.0
    hold_in_region: bool = False
    hold_fade: float = 0.0
    hold_escape: bool = False
    escape_trigger: bool = False
    map_workers: int = 0
    trigger_init: float = 0.0
    trigger_log_std_init: float | None = None
    timesteps: int = 200_000
    seed: int = 0
    n_envs: int = 1
    num_cpus: int = 0
    torch_threads: int = 1
    checkpoint_freq: int = 50_000
    progress: bool = True
    backend: str = "sb3"
    critic: str = "mappo"
    value_norm: bool = True
    n_steps: int = 256
    batch_size: int = 512
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -0.7
    net_arch: tuple = (64, 64)
    max_steps: InitVar[int | None] = None  # deprecated name of max_cycles

    def __post_init__(self, max_steps: int | None = None):
        if max_steps is not None:
            given = None if self.max_cycles == 300 else self.max_cycles
            object.__setattr__(self, "max_cycles", V.renamed(
                self.config_kind, "max_cycles", given, "max_steps", max_steps, None))
        object.__setattr__(self, "scenario", str(self.scenario))
        if not isinstance(self.params or {}, dict):
            raise ConfigError(f"params must be a dict of parameters, got {self.params!r}")
        object.__setattr__(self, "params", dict(self.params or {}))
        try:
            if isinstance(self.net_arch, str | bytes):  # "64" would read as (6, 4)
                raise TypeError
            arch = tuple(int(h) for h in self.net_arch)
        except (TypeError, ValueError):
            raise ConfigError(f"net_arch must be layer sizes, got {self.net_arch!r}") from None
        object.__setattr__(self, "net_arch", arch)
        for name, length in (("episode_lengths", 2), ("lagrangian_gains", 3),
                             ("mixed_sizes", None)):
            value = getattr(self, name)
            try:
                value = tuple(value)
            except TypeError:
                raise ConfigError(f"{name} must be a list, got {value!r}") from None
            if value and length is not None and len(value) != length:
                raise ConfigError(f"{name} must have {length} entries, got {list(value)}")
            object.__setattr__(self, name, value)
        for lo_hi in (self.episode_lengths,):
            for v in lo_hi:
                V.integer("", "episode_lengths entry", v, low=1)
            if lo_hi and lo_hi[0] > lo_hi[1]:
                raise ConfigError(f"episode_lengths must be (lo, hi) with lo <= hi, got "
                                  f"{list(lo_hi)}")
        for v in self.mixed_sizes:
            V.integer("", "mixed_sizes entry", v, low=2)
        if self.mixed_sizes and len(self.mixed_sizes) > self.n_envs:
            raise ConfigError(f"mixed_sizes {list(self.mixed_sizes)} needs n_envs >= "
                              f"{len(self.mixed_sizes)} (one copy per size), got {self.n_envs}")
        if self.mixed_sizes and self.num_cpus > 1:
            raise ConfigError("mixed_sizes needs the env copies in this process (num_cpus 0 "
                              "or 1)")
        for v in self.lagrangian_gains:
            V.number("", "lagrangian_gains entry", v, low=0.0)
        if self.env_version not in ENV_VERSIONS:
            raise ConfigError(f"env_version must be one of {ENV_VERSIONS}, got "
                              f"{self.env_version!r}")
        V.boolean("", "residual", self.residual)
        from ..envs.los_coordination import ACTION_MODES, NOMINALS

        V.choice("", "nominal", self.nominal, NOMINALS)
        V.choice("", "action_mode", self.action_mode, ACTION_MODES)
        V.number("", "subgoal_range", self.subgoal_range, low=0.0)
        for name in ("time_left", "in_region", "progress_clock", "hold_in_region",
                     "hold_escape", "escape_trigger"):
            V.boolean("", name, getattr(self, name))
        for name in ("region_reward", "success_reward", "progress_reward", "hold_fade"):
            V.number("", name, getattr(self, name), low=0.0)
        if self.hold_fade and not self.hold_in_region:
            raise ConfigError("hold_fade shapes hold_in_region's hold: give --hold-in-region "
                              "too")
        if self.hold_escape and self.nominal != "escape":
            raise ConfigError("hold_escape holds the escape controller's escapes: give "
                              "--nominal escape too")
        if self.escape_trigger and self.nominal != "escape":
            raise ConfigError("escape_trigger starts the escape controller's escapes: give "
                              "--nominal escape too")
        V.integer("", "map_workers", self.map_workers, low=0)
        if self.map_workers and self.backend != "torchrl":
            raise ConfigError("map_workers makes the batched env's generated maps ahead: "
                              "backend 'torchrl' only")
        V.number("", "trigger_init", self.trigger_init, low=-1.0, high=1.0)
        if self.trigger_log_std_init is not None:
            V.number("", "trigger_log_std_init", self.trigger_log_std_init)
        if not self.escape_trigger and (self.trigger_init or
                                        self.trigger_log_std_init is not None):
            raise ConfigError("trigger_init and trigger_log_std_init shape the escape "
                              "trigger's vote: give --escape-trigger too")
        if self.escape_trigger and self.backend != "torchrl":
            raise ConfigError("escape_trigger (a third action entry) is trained with backend "
                              "'torchrl' only")
        if self.residual and self.action_mode == "subgoal":
            raise ConfigError("residual adds to a velocity command; a sub-goal action is an "
                              "offset that is 0 at the nominal command already: use one")
        if self.nominal != "task" and not (self.residual or self.action_mode == "subgoal"
                                           or self.progress_clock):
            raise ConfigError(f"nominal={self.nominal!r} drives the residual's scripted "
                              f"command or the sub-goal actions; set residual or "
                              f"action_mode='subgoal'")
        V.number("", "team_reward", self.team_reward, low=0.0, high=1.0)
        V.choice("", "team_reward_scope", self.team_reward_scope, TEAM_SCOPES)
        if self.cost_limit is not None:
            V.number("", "cost_limit", self.cost_limit, low=0.0, high=1.0)
            if self.intervention_penalty or self.penalty_ramp:
                raise ConfigError("cost_limit sets the intervention penalty by a Lagrange "
                                  "multiplier; leave intervention_penalty and penalty_ramp 0")
            if self.num_cpus > 1:
                raise ConfigError("cost_limit needs the env copies in this process (num_cpus "
                                  "0 or 1): the multiplier sets the shields' penalty")
        V.choice("", "shield", self.shield, METHODS)
        V.choice("", "learn_from", self.learn_from, LEARN_FROM)
        V.choice("", "backend", self.backend, BACKENDS)
        V.choice("", "critic", self.critic, CRITICS)
        V.boolean("", "value_norm", self.value_norm)
        if self.backend != "torchrl" and (self.critic != "mappo" or not self.value_norm):
            raise ConfigError("critic and value_norm are options of backend 'torchrl' (SB3 "
                              "and RLlib train a per-robot critic without value "
                              "normalisation)")
        if self.backend == "torchrl":
            unsupported = [name for name, on in (
                ("learn_from='applied'", self.learn_from == "applied"),
                ("penalty_ramp", bool(self.penalty_ramp)),
                ("mixed_sizes", bool(self.mixed_sizes)),
                ("num_cpus", self.num_cpus > 1)) if on]
            if unsupported:
                raise ConfigError(f"{', '.join(unsupported)}: not available with backend "
                                  f"'torchrl' (one batched env of n_envs copies in this "
                                  f"process, PPO on the sampled action); leave them unset")
        if self.backend == "rllib":
            sb3_only = [name for name, on in (
                ("learn_from='applied'", self.learn_from == "applied"),
                ("penalty_ramp", bool(self.penalty_ramp)),
                ("cost_limit", self.cost_limit is not None),
                ("mixed_sizes", bool(self.mixed_sizes))) if on]
            if sb3_only:
                raise ConfigError(f"{', '.join(sb3_only)}: SB3 backend only (built on its "
                                  f"callbacks and vector env); leave them unset with backend "
                                  f"'rllib'")
            if self.num_cpus > 1:
                raise ConfigError("num_cpus sets SB3's worker processes; with backend "
                                  "'rllib' the copies run in Ray env runners "
                                  "(--num-env-runners), so leave num_cpus 0")
        V.choice("", "dynamics", self.dynamics, DYNAMICS)
        if self.num_robots is not None:
            V.integer("", "num_robots", self.num_robots, low=2)
        for name, low in (("max_cycles", 1), ("held_edges", 0), ("neighbours", 0),
                          ("own_neighbours", 0), ("other_neighbours", 0), ("timesteps", 1),
                          ("n_envs", 1),
                          ("num_cpus", 0), ("torch_threads", 1), ("checkpoint_freq", 0),
                          ("n_steps", 2), ("batch_size", 2), ("n_epochs", 1)):
            V.integer("", name, getattr(self, name), low=low)
        V.integer("", "seed", self.seed, low=0)
        V.boolean("", "progress", self.progress)
        V.boolean("", "observe_correction", self.observe_correction)
        for name in ("correction_penalty", "intervention_penalty", "disconnect_penalty",
                     "ent_coef", "vf_coef", "max_grad_norm"):
            V.number("", name, getattr(self, name), low=0.0)
        V.number("", "learning_rate", self.learning_rate, low=0.0, low_open=True)  # 0: no update
        V.number("", "penalty_ramp", self.penalty_ramp, low=0.0, high=1.0)
        for name in ("gamma", "gae_lambda", "clip_range"):
            V.number("", name, getattr(self, name), low=0.0, high=1.0, low_open=True)
        V.number("", "log_std_init", self.log_std_init)
        if not self.net_arch or min(self.net_arch) < 1:
            raise ConfigError(f"net_arch must be positive layer sizes, got {self.net_arch!r}")
        split_params(self.params)  # unknown names fail here

    @classmethod
    def from_dict(cls, data):
        """As :meth:`ConfigMixin.from_dict`; a config saved before ``env_version`` existed
        was trained on ``los_coordination_v1`` and loads as ``env_version=1``."""
        if isinstance(data, dict) and "env_version" not in data:
            data = dict(data, env_version=1)
        return super().from_dict(data)

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`mlccst_env.parallel_env` for this run."""
        limits, _ = split_params(self.params)
        out = {"scenario": self.scenario, "num_robots": self.num_robots,
               "dynamics": self.dynamics, "max_cycles": self.max_cycles,
               "params": limits, "disconnect_penalty": self.disconnect_penalty,
               **self.env_options()}
        if self.team_reward:
            out["team_reward"] = self.team_reward
            out["team_reward_scope"] = self.team_reward_scope
        for name in ("region_reward", "success_reward"):
            if getattr(self, name):
                out[name] = getattr(self, name)
        if self.progress_reward != 1.0:
            out["progress_reward"] = self.progress_reward
        return out

    def env_options(self) -> dict[str, Any]:
        """The env options this run's policy needs to see and act as it was trained (empty:
        the defaults of ``los_coordination_v2``): the observation options, the nominal
        controller and the action mode, and, for a v1 run, v1's task;
        :class:`~mlccst_env.training.TrainedPolicy` carries them as ``env_options``."""
        out: dict[str, Any] = {}
        if self.env_version == 1:
            from ..los_coordination_v1 import V1_TASK

            out.update(V1_TASK)
        if self.neighbours != 6:
            out["neighbours"] = self.neighbours
        if self.held_edges:
            out["held_edges"] = self.held_edges
        if self.observe_correction:
            out["correction"] = True
        if self.own_neighbours:
            out["own_neighbours"] = self.own_neighbours
        if self.other_neighbours:
            out["other_neighbours"] = self.other_neighbours
        if self.residual:
            out["scripted"] = True
        for name in ("time_left", "in_region", "progress_clock"):
            if getattr(self, name):
                out[name] = True
        if self.action_mode != "command":
            out["action_mode"] = self.action_mode
            out["subgoal_range"] = self.subgoal_range
        if self.nominal != "task":
            out["nominal"] = self.nominal
        if self.hold_in_region:
            out["hold_in_region"] = True
        if self.hold_fade:
            out["hold_fade"] = self.hold_fade
        if self.hold_escape:
            out["hold_escape"] = True
        if self.escape_trigger:
            out["escape_trigger"] = True
        return out

    @property
    def action_dim(self) -> int:
        """Entries of one robot's action: 2, or 3 with ``escape_trigger`` (the vote)."""
        return 3 if self.escape_trigger else 2

    @property
    def zero_output(self) -> bool:
        """Whether the policy's action layer starts at zero: the run starts from the nominal
        controller (a residual, or sub-goal offsets of 0)."""
        return self.residual or self.action_mode == "subgoal"

    def team_sizes(self) -> tuple[int | None, ...]:
        """Team size of each env copy (``None``: the scenario's own count)."""
        if not self.mixed_sizes:
            return (self.num_robots,) * self.n_envs
        return tuple(int(self.mixed_sizes[k % len(self.mixed_sizes)])
                     for k in range(self.n_envs))

    def shield_kwargs(self) -> dict[str, Any]:
        """The shield's knobs among ``params`` (for :class:`~mlccst_env.wrappers.MLCCSTShield`)."""
        return split_params(self.params)[1]
