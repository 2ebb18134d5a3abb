"""PettingZoo -> Stable-Baselines3 vector env, behind one small interface of our own.

Parameter sharing: every robot of every env copy is one slot of the vec env, so one SB3
policy acts for all robots. With N robots and ``n_envs`` copies the vec env has
``num_envs = N * n_envs`` slots, slot ``k * N + i`` being robot i of copy k (with
``TrainConfig.mixed_sizes`` the copies differ in size: slot ``offsets[k] + i``):

==========================  ===========================================================
``reset()``                 observations (N * n_envs, obs_dim) float32
``step(actions)``           actions (N * n_envs, 2) -> observations, rewards
                            (N * n_envs,) float32, dones (N * n_envs,) bool, infos (list)
==========================  ===========================================================

The rest of :mod:`mlccst_env.training` only uses :func:`make_vec_env` and the
:class:`SharedPolicyVecEnv` attributes (``team_sizes``, ``offsets``, ``n_envs``, ``num_envs``,
``shields()``), so the backend can be swapped when PettingZoo retires SuperSuit. Two
backends with the same semantics: in this process (``num_cpus`` 0 or 1, the default) the
copies are stepped on arrays by :class:`~.vector.InProcessCopies`; with worker processes
(``num_cpus >= 2``) by SuperSuit's ``pettingzoo_env_to_vec_env_v1`` (one Markov vector env
per copy) under the constructor behind ``concat_vec_envs_v1``. What this module adds over
``concat_vec_envs_v1(..., base_class="stable_baselines3")``:

- one factory per copy instead of cloudpickled clones of one env (each copy is built fresh,
  knows its index, and no solver state is pickled);
- seeding that does not depend on the process layout: ``seed(s)`` then ``reset()`` starts copy
  k from ``s + k`` (SuperSuit's worker processes would hand overlapping seeds ``s + p + j``);
- ``infos[slot]["TimeLimit.truncated"]`` at the time limit, so SB3 bootstraps the value of the
  final observation instead of treating truncation as a terminal state;
- the final step's infos survive the auto-reset (SuperSuit merges the reset infos over them,
  so ``infos[slot]["connected"]`` and the flat ``shield_*`` keys at a done step describe the
  *new* episode); the figures of the step itself are in ``infos[slot]["train"]``
  (:class:`StepRecorder`).

This is also the answer to SuperSuit's generic recipe (``concat_vec_envs_v1(...,
base_class="stable_baselines3")``), which can be neither seeded (``ConcatVecEnv`` has no
``seed``: ``PPO(..., seed=0)`` raises ``AttributeError``) nor bootstrapped at the time limit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from .. import validation as V
from ..envs.actions import velocity_to_action
from ..errors import ConfigError, InputError, require
from .config import TrainConfig

__all__ = ["SharedPolicyVecEnv", "StepRecorder", "make_parallel_env", "make_vec_env"]

_SEED_KEY = "mlccst_train_seed"
if TYPE_CHECKING:  # pragma: no cover
    from stable_baselines3.common.vec_env import VecEnv as _VecEnv
else:
    _VecEnv = require("stable_baselines3.common.vec_env", "train").VecEnv


class StepRecorder(BaseParallelWrapper):
    """Outermost wrapper of a shielded env: puts each step's shield figures into the infos.

    ``infos[agent]["train"]`` = ``{"applied": (2,) float64 m/s, "nominal": (2,) float64 m/s,
    "applied_action": (2,) float64 (the applied velocity as an env action, in the policy's
    units), "status": str, "intervened", "fallback", "collided", "disconnected",
    "corrected"}``; the four team flags are the team's for that step, taken as increments of
    the :class:`~mlccst_env.wrappers.ShieldStats` (so they use exactly the shield's
    definitions); ``corrected`` is this robot's own (``ShieldReport.corrected``).

    :param env: an :class:`~mlccst_env.wrappers.MLCCSTShield`, or a
        :class:`~.residual.ResidualActions` over one.
    :param index: the copy's index k; a reset with ``options={"mlccst_train_seed": s}`` seeds
        it with ``s + k``.
    :param episode_lengths: ``(lo, hi)``: each episode's length (the env's ``max_cycles``)
        drawn uniformly from [lo, hi] at reset, from a generator seeded with the copy's seed;
        ``None``: the env's own ``max_cycles``.
    """

    _FLAGS = (("intervened", "intervened"), ("fallback", "fallbacks"),
              ("collided", "collisions"), ("disconnected", "disconnections"))

    def __init__(self, env, index: int = 0, episode_lengths: tuple | None = None):
        super().__init__(env)
        self.index = int(index)
        self.episode_lengths = tuple(episode_lengths) if episode_lengths else None
        self._lengths = np.random.default_rng([self.index, 0x1E])
        from ..wrappers import MLCCSTShield

        shield = env  # the shield itself, not a wrapper that forwards its attributes
        while not isinstance(shield, MLCCSTShield):
            shield = shield.env
        self._shield = shield

    @property
    def shield(self):
        """The :class:`~mlccst_env.wrappers.MLCCSTShield` of this copy."""
        return self._shield

    def reset(self, seed=None, options=None):
        if options and _SEED_KEY in options:
            options = dict(options)
            seed = int(options.pop(_SEED_KEY)) + self.index
        if self.episode_lengths:
            if seed is not None:
                self._lengths = np.random.default_rng([int(seed), 0x1E])
            lo, hi = self.episode_lengths
            self.unwrapped.max_cycles = int(self._lengths.integers(lo, hi + 1))
        return self.env.reset(seed=seed, options=options or None)

    def step(self, actions):
        shield = self._shield
        stats = shield.stats
        before = [getattr(stats, name) for _, name in self._FLAGS]
        obs, rew, term, trunc, infos = self.env.step(actions)
        flags = {key: getattr(stats, name) > b
                 for (key, name), b in zip(self._FLAGS, before, strict=True)}
        base = self.env.unwrapped
        u = np.array(shield.last_applied)  # one copy each; the infos hold row views of it
        u_hat = np.array(shield.last_nominal)
        act = velocity_to_action(u, base.limits.u_max, base.action_scale)
        rep = shield.last_report
        if rep is None:  # pragma: no cover - MLCCSTShield.step() always sets it
            raise RuntimeError("MLCCSTShield.step() left no report")
        corrected = rep.corrected.tolist()
        for i, agent in enumerate(self.env.possible_agents):
            if agent in infos:
                infos[agent]["train"] = dict(flags, status=rep.status, applied=u[i],
                                             nominal=u_hat[i], applied_action=act[i],
                                             corrected=corrected[i])
        return obs, rew, term, trunc, infos


def make_parallel_env(config: TrainConfig, index: int = 0, render_mode: str | None = None,
                      num_robots: int | None = None):
    """The env one copy runs: ``StepRecorder(MLCCSTShield(parallel_env(...)))``, with
    :class:`~.residual.ResidualActions` between the two for a residual run.

    ``shield="none"`` still goes through the wrapper (method ``"none"`` passes the nominal
    action through), so the statistics are recorded the same way with and without the shield.

    :param num_robots: this copy's team size (default ``config.num_robots``).
    """
    from .. import parallel_env
    from ..wrappers import MLCCSTShield

    kwargs = config.env_kwargs()
    if num_robots is not None:
        kwargs["num_robots"] = num_robots
    env = parallel_env(**kwargs, render_mode=render_mode)
    env = MLCCSTShield(env, method=config.shield, correction_penalty=config.correction_penalty,
                       intervention_penalty=config.intervention_penalty,
                       **config.shield_kwargs())
    if config.residual:
        from .residual import ResidualActions

        env = ResidualActions(env)
    return StepRecorder(env, index=index, episode_lengths=config.episode_lengths or None)


class _CopyFactory:
    """Picklable factory of copy k as a SuperSuit Markov vector env (N slots)."""

    def __init__(self, config: TrainConfig, index: int):
        self.config, self.index = config, index

    def __call__(self):
        ss = require("supersuit", "train")
        return ss.pettingzoo_env_to_vec_env_v1(self.parallel())

    def parallel(self):
        """The copy as a parallel env (what :class:`~.vector.InProcessCopies` steps)."""
        return make_parallel_env(self.config, self.index,
                                 num_robots=self.config.team_sizes()[self.index])


def make_vec_env(config: TrainConfig, n_envs: int | None = None, num_cpus: int | None = None):
    """A :class:`SharedPolicyVecEnv` of ``n_envs`` copies (default ``config.n_envs``).

    :param num_cpus: worker processes (default ``config.num_cpus``); 0 or 1 keeps every copy
        in this process, stepped on arrays (:class:`~.vector.InProcessCopies`, the semantics
        of SuperSuit's route without its per-step conversions; then
        :meth:`SharedPolicyVecEnv.shields` reaches the wrappers); 2 or more runs the copies in
        SuperSuit's worker processes.
    """
    if not isinstance(config, TrainConfig):
        raise ConfigError(f"make_vec_env takes a TrainConfig, got {type(config).__name__}")
    n_envs = config.n_envs if n_envs is None else int(n_envs)
    num_cpus = config.num_cpus if num_cpus is None else int(num_cpus)
    if n_envs < 1 or num_cpus < 0:
        raise ConfigError(f"need n_envs >= 1 and num_cpus >= 0, got {n_envs}, {num_cpus}")
    require("supersuit", "train")
    factories = [_CopyFactory(config, k) for k in range(n_envs)]
    if min(num_cpus, n_envs) <= 1:
        from .vector import InProcessCopies

        venv = InProcessCopies([f.parallel for f in factories])
        return SharedPolicyVecEnv(venv, team_sizes=venv.team_sizes)
    from supersuit.vector import MakeCPUAsyncConstructor

    probe = make_parallel_env(config)
    agent = probe.possible_agents[0]
    obs_space, act_space = probe.observation_space(agent), probe.action_space(agent)
    num_robots = len(probe.possible_agents)
    probe.close()
    venv = MakeCPUAsyncConstructor(min(num_cpus, n_envs))(factories, obs_space, act_space)
    return SharedPolicyVecEnv(venv, team_sizes=[num_robots] * n_envs)


class SharedPolicyVecEnv(_VecEnv):
    """SB3 ``VecEnv`` over a gymnasium-style vector env of robot slots (module docstring).

    :param venv: a gymnasium-style vector env with ``num_envs = sum(team_sizes)`` slots
        returning ``(obs, rewards, terminations, truncations, infos)``.
    :param team_sizes: robots of each copy (``n_envs = len(team_sizes)``).
    """

    def __init__(self, venv, team_sizes):
        self.venv = venv
        self.team_sizes = [int(n) for n in team_sizes]
        self.n_envs = len(self.team_sizes)
        #: first slot of each copy, plus the total
        self.offsets = np.concatenate([[0], np.cumsum(self.team_sizes)]).astype(int)
        if venv.num_envs != self.offsets[-1]:
            raise ConfigError(f"vector env has {venv.num_envs} slots, expected "
                              f"{self.team_sizes} robots in {self.n_envs} copies")
        self._pending_seed: int | None = None
        self._actions: np.ndarray | None = None
        self._closed = False
        super().__init__(venv.num_envs, venv.observation_space, venv.action_space)

    # ---- SB3 VecEnv interface
    def seed(self, seed: int | None = None):
        if seed is None:
            seed = int(np.random.default_rng().integers(2**31 - 1))
        pending = V.seed("SharedPolicyVecEnv.seed", seed) or 0  # not None: seed is set
        self._pending_seed = pending
        return [pending + k for k, n in enumerate(self.team_sizes) for _ in range(n)]

    def reset(self):
        if self._closed:
            raise InputError("this vec env is closed; make a new one")
        options = None
        if self._pending_seed is not None:
            options = {_SEED_KEY: self._pending_seed}
            self._pending_seed = None
        obs, infos = self.venv.reset(options=options)
        self.reset_infos = list(infos)
        return obs

    def step_async(self, actions) -> None:
        if self._closed:
            raise InputError("this vec env is closed; make a new one")
        a = np.asarray(actions, dtype=np.float32)
        if a.ndim != 2 or a.shape[0] != self.num_envs:
            raise InputError(f"actions must have shape ({self.num_envs}, action_dim): one row "
                             f"per robot slot, got {a.shape}")
        self._actions = a

    def step_wait(self):
        obs, rew, term, trunc, infos = self.venv.step(self._actions)
        term = np.asarray(term, dtype=bool)
        trunc = np.asarray(trunc, dtype=bool)
        dones = term | trunc
        infos = list(infos)
        for i in np.flatnonzero(dones):
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        return obs, np.asarray(rew, dtype=np.float32), dones, infos

    def close(self) -> None:
        if not self._closed:  # twice is fine, as for Gymnasium envs
            self._closed = True
            self.venv.close()

    def get_attr(self, attr_name, indices=None):
        if attr_name == "render_mode":
            return [None] * len(list(self._get_indices(indices)))
        raise AttributeError(f"SharedPolicyVecEnv does not forward attribute {attr_name!r}")

    def set_attr(self, attr_name, value, indices=None) -> None:
        raise AttributeError(f"SharedPolicyVecEnv does not forward attribute {attr_name!r}")

    def env_method(self, method_name, *args, indices=None, **kwargs):
        raise AttributeError(f"SharedPolicyVecEnv does not forward method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(list(self._get_indices(indices)))

    # ---- ours
    @property
    def num_robots(self) -> int:
        """Robots per copy (the same in every copy; else see :attr:`team_sizes`)."""
        if len(set(self.team_sizes)) != 1:
            raise AttributeError("the copies differ in size; use team_sizes")
        return self.team_sizes[0]

    def shields(self) -> list | None:
        """The :class:`MLCCSTShield` of every copy when in-process, else ``None``."""
        if hasattr(self.venv, "shields"):
            return self.venv.shields()
        copies = getattr(self.venv, "vec_envs", None)
        if copies is None:
            return None
        return [c.par_env.shield for c in copies]
