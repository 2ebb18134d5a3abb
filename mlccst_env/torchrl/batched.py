"""The batched TorchRL env (:class:`LOSCoordinationEnv`; the package docstring has the keys)."""

from __future__ import annotations

import inspect

import numba
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .. import validation as V
from ..envs.actions import from_array, to_velocity
from ..envs.arguments import check_env_kwargs
from ..envs.batch import BatchAdvance
from ..envs.los_coordination import INFO_LEVELS
from ..errors import ConfigError, InputError
from ..scenarios.prefetch import MapPrefetcher
from ..shield.params import METHODS
from ..shield.report import INFO_KEYS, neutral_info
from ..wrappers.batch import BatchShield

__all__ = ["INFO_LEVELS", "LOSCoordinationEnv"]

#: the infos ``info_level="basic"`` leaves out (NaN)
_DIAGNOSTICS = ("lambda2", "subgroup_lambda2")

#: the env's infos shared by the team, broadcast to every robot
_TEAM_KEYS = ("connected", "lambda2", "all_subgroups_connected", "min_robot_distance",
              "min_obstacle_distance", "step")
_ROBOT_KEYS = ("subgroup", "subgroup_connected", "subgroup_lambda2", "target_distance",
               "task_distance", "cost")


def _check_finite(actions: np.ndarray) -> None:
    """Raise the InputError naming the copy and the robot of a non-finite action (B, N, dim)."""
    if np.isfinite(actions).all():
        return
    for k in range(len(actions)):
        try:
            from_array(actions[k], actions.shape[1], actions.shape[2])
        except InputError as exc:
            raise InputError(f"copy {k}: {exc}") from None


_CPU = torch.device("cpu")


def _tensordict(entries: dict, batch_size: torch.Size) -> TensorDict:
    """A TensorDict of ``entries`` (tensors, nested TensorDicts), all of our making and of
    the right shapes, built without the public constructor's checks (half of the output's
    cost per step; ``TensorDict._new_unsafe`` is in every tensordict the ``torchrl`` extra
    allows)."""
    return TensorDict._new_unsafe(entries, batch_size=batch_size, device=_CPU)


def _threads_like_torch() -> None:
    """The compiled kernels' threads (``prange`` over the copies) set to torch's count, so
    ``torch.set_num_threads(1)`` means one busy core; each copy's arithmetic is its own, so
    any count gives the same bits."""
    asked = torch.get_num_threads()
    # the first numba.get_num_threads() starts numba's thread pool; with its OpenMP layer
    # that sets the process's OpenMP count, which is torch's: 1 thread asked became 2
    have = numba.get_num_threads()
    if torch.get_num_threads() != asked:
        torch.set_num_threads(asked)
    want = max(1, min(asked, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    if have != want:
        numba.set_num_threads(want)


class LOSCoordinationEnv(EnvBase):
    """B copies of ``los_coordination_v2`` (optionally shielded) as one TorchRL env.

    :param num_envs: B, the batch size.
    :param num_robots: N per copy (``None``: the scenario's count).
    :param shield: ``"mlccst"``, ``"fixed"``, ``"mccst"``, ``"none"`` (the wrapper with the
        nominal passed through) or ``None`` (no wrapper: no ``shield_*`` infos).
    :param group_map: ``"robot"`` (one group of N, one shared policy in TorchRL/BenchMARL) or
        ``"subgroup"`` (one group per subgroup: separate policies unless shared by hand).
    :param return_state: add the env's ``state()`` as ``"state"``.
    :param shield_params: the filter's knobs (``MLCCSTShield(..., **shield_params)``);
        ``correction_penalty`` / ``intervention_penalty`` are taken there too.
    :param device: where the output tensors live (the simulation runs on the CPU).
    :param episode_lengths: ``(lo, hi)``: each copy's episode length (its env's
        ``max_cycles``, which the ``time_left`` observation reads) drawn from [lo, hi] at its
        reset, from a generator seeded ``[seed + k, 0x1E]`` by :meth:`set_seed` (``[k,
        0x1E]`` before); ``None``: every episode is ``max_cycles`` long.
    :param info_level: ``"full"`` (the default): every info; ``"basic"``: the per-step
        diagnostics no observation or reward reads are not computed, and their infos
        (``lambda2``, ``subgroup_lambda2``) are NaN: the algebraic connectivity is an
        eigenvalue problem per subgroup and per team, about 40 % of the compiled env step
        at N = 8 (``benchmarks/bench_torchrl.py``). Observations, rewards, costs and every
        other info are the same at both levels.
    :param map_workers: with ``scenario="random"`` (a new generated map per episode), this
        many worker processes make each copy's next map while the copies step
        (:class:`~mlccst_env.scenarios.prefetch.MapPrefetcher`: the same maps, bit for bit;
        a reset then takes about a fifth of the time). 0 (the default): every reset makes
        its own map.
    :param env_kwargs: everything else goes to :func:`mlccst_env.parallel_env` (scenario,
        dynamics, max_cycles, observation options, reward terms, ...).
    """

    def __init__(self, num_envs: int = 1, num_robots: int | None = 8,
                 shield: str | None = "mlccst", group_map: str = "robot",
                 return_state: bool = False, shield_params: dict | None = None,
                 device: str | torch.device = "cpu", episode_lengths: tuple | None = None,
                 info_level: str = "full", map_workers: int = 0, **env_kwargs):
        check_env_kwargs("LOSCoordinationEnv", env_kwargs,
                         also=inspect.signature(LOSCoordinationEnv.__init__).parameters)
        V.integer("", "num_envs", num_envs, low=1)
        if shield is not None:
            V.choice("", "shield", shield, METHODS)
        V.choice("", "group_map", group_map, ("robot", "subgroup"))
        V.boolean("", "return_state", return_state)
        self.info_level = V.choice("", "info_level", info_level, INFO_LEVELS)
        V.integer("", "map_workers", map_workers, low=0)
        if shield_params is not None and not isinstance(shield_params, dict):
            raise ConfigError(f"shield_params must be a dict of filter knobs, got "
                              f"{shield_params!r}")
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        from .. import parallel_env
        from ..wrappers import MLCCSTShield

        self._copies: list = []
        #: a user took :attr:`copies`: the next step reloads every copy's state from them
        self._touched = False
        #: the infos (keys, B, N) of the last output, for the copies a partial reset leaves
        self._last_infos: np.ndarray | None = None
        for _ in range(int(num_envs)):
            par = parallel_env(num_robots=num_robots, info_level=info_level, **env_kwargs)
            self._copies.append(par if shield is None
                               else MLCCSTShield(par, method=shield, **(shield_params or {})))
        base = self._copies[0].unwrapped
        #: the maps made ahead for every copy (``map_workers``), else None
        self.prefetch: MapPrefetcher | None = None
        if map_workers:
            if base.maps is None:
                raise ConfigError("map_workers makes generated maps ahead: it needs "
                                  "scenario='random' (a new map per episode)")
            self.prefetch = MapPrefetcher(base.maps, map_workers)
            for c in self._copies:
                c.unwrapped.prefetch = self.prefetch
        self.num_robots = len(base.possible_agents)
        self.shield_method = shield
        self.return_state = bool(return_state)
        self._u_max, self._scale = base.limits.u_max, base.action_scale
        #: each copy maps its own actions through its nominal controller (sub-goals, holds)
        self._through_nominal = base.actions_through_nominal
        #: entries of a robot's action (3 with the env's ``escape_trigger``)
        self._action_dim = base.action_dim
        if episode_lengths is not None:
            pair = list(episode_lengths) if V.is_sequence(episode_lengths) else []
            if len(pair) != 2:
                raise ConfigError(f"episode_lengths must be a (lo, hi) pair of integers, got "
                                  f"{episode_lengths!r}")
            lo, hi = (V.integer("", f"episode_lengths[{i}]", v) for i, v in enumerate(pair))
            if not 1 <= lo <= hi:
                raise ConfigError(f"episode_lengths must be (lo, hi) with 1 <= lo <= hi, got "
                                  f"{list(episode_lengths)}")
        self.episode_lengths = None if episode_lengths is None else (lo, hi)
        self._length_rngs = [np.random.default_rng([k, 0x1E]) for k in range(int(num_envs))]
        groups = np.asarray(base.scenario.groups)
        if group_map == "robot":
            self.group_map = {"robot": list(range(self.num_robots))}
        else:
            self.group_map = {f"subgroup_{g}": np.flatnonzero(groups == g).tolist()
                              for g in range(base.scenario.num_subgroups)}
        self._info_keys = _TEAM_KEYS + _ROBOT_KEYS + (
            (*INFO_KEYS, "applied_speed") if shield is not None else ())
        self._seeds: list[int | None] = [None] * int(num_envs)
        #: the compiled filter step of all copies (single integrator; one call per map or
        #: per copy), else None: each copy is filtered by its own wrapper
        #: (``mlccst_env.wrappers.batch``)
        self.batch_shield = BatchShield.build(self._copies) if shield not in (None, "none") \
            else None
        #: the compiled advance of all copies (world step, observations, rewards, infos in
        #: one call; ``mlccst_env.envs.batch``) where it reproduces the env, else None
        self.batch_advance = None
        if shield is None or self.batch_shield is not None:
            pens = [(float(getattr(c, "correction_penalty", 0.0)),
                     float(getattr(c, "intervention_penalty", 0.0))) for c in self._copies]
            self.batch_advance = BatchAdvance.build([c.unwrapped for c in self._copies], pens,
                                                    lambda2=self.info_level == "full")
        self._make_specs(base)

    @property
    def copies(self) -> list:
        """The B PettingZoo envs (shielded: their :class:`~mlccst_env.wrappers.MLCCSTShield`
        wrappers), up to date: the compiled step keeps their state in arrays and writes it
        to them when they are taken here. The next step then reloads every copy's state from
        them, so what a user changes in a copy is seen."""
        self._sync()
        self._touched = True
        return self._copies

    def _sync(self, k: int | None = None) -> None:
        """Write the compiled steps' state into copy k (every copy: None)."""
        if self.batch_shield is not None:
            self.batch_shield.sync(k)
        if self.batch_advance is not None:
            self.batch_advance.sync(k)

    def _reload(self) -> None:
        """After a user took :attr:`copies`: every copy's state back into the arrays."""
        self._touched = False
        adv = self.batch_advance
        for k in range(len(self._copies)):
            if self.batch_shield is not None:
                self.batch_shield.refresh_fixed(k)
            if adv is not None and adv.applies():
                adv.load(k)

    # ------------------------------------------------------------------ specs
    def _make_specs(self, base) -> None:
        b = self.batch_size
        space = base.observation_space(base.possible_agents[0])
        low = torch.as_tensor(space.low, dtype=torch.float32)
        high = torch.as_tensor(space.high, dtype=torch.float32)
        bound = float(base.action_space(base.possible_agents[0]).high[0])
        obs, act, rew, done = {}, {}, {}, {}
        for name, members in self.group_map.items():
            n = len(members)
            shape = (*b, n)
            obs[name] = Composite(
                observation=Bounded(low.expand(*shape, -1), high.expand(*shape, -1),
                                    shape=(*shape, len(low)), dtype=torch.float32),
                info=Composite({k: Unbounded(shape=shape, dtype=torch.float32)
                                for k in self._info_keys}, shape=shape),
                shape=shape)
            act[name] = Composite(action=Bounded(-bound, bound,
                                                 shape=(*shape, base.action_dim),
                                                 dtype=torch.float32), shape=shape)
            rew[name] = Composite(reward=Unbounded(shape=(*shape, 1), dtype=torch.float32),
                                  shape=shape)
            done[name] = Composite({k: Categorical(2, shape=(*shape, 1), dtype=torch.bool)
                                    for k in ("done", "terminated", "truncated")}, shape=shape)
        if self.return_state:
            s = base.state_space
            obs["state"] = Bounded(torch.as_tensor(s.low).expand(*b, -1),
                                   torch.as_tensor(s.high).expand(*b, -1),
                                   shape=(*b, s.shape[0]), dtype=torch.float32)
        self.observation_spec = Composite(obs, shape=b)
        self.action_spec = Composite(act, shape=b)
        self.reward_spec = Composite(rew, shape=b)
        self.done_spec = Composite(
            {**done, **{k: Categorical(2, shape=(*b, 1), dtype=torch.bool)
                        for k in ("done", "terminated", "truncated")}}, shape=b)

    # ------------------------------------------------------------------ episode
    def _set_seed(self, seed: int | None):
        """Copy b is reset next with ``seed + b``."""
        seed = V.seed("set_seed()", seed)
        self._seeds = [None if seed is None else seed + k for k in range(len(self._copies))]
        if seed is not None:
            self._length_rngs = [np.random.default_rng([seed + k, 0x1E])
                                 for k in range(len(self._copies))]
        return seed

    def _fill_infos(self, out: np.ndarray, k: int, copy, rep, shield=None,
                    moved: bool = True) -> None:
        """Write copy k's infos into ``out`` (keys, B, N) float32, in :attr:`_info_keys`
        order (the env's team and robot figures, then the shield's: of ``rep``, or the rows
        ``shield`` (keys, N) of the compiled batch step, and last the robots' applied speed
        of the copy's last step, 0 when it was just reset: ``moved=False``)."""
        base = copy.unwrapped
        team = base._team_info(base.world)
        row = 0
        for key in _TEAM_KEYS:
            out[row, k] = team[key]
            row += 1
        robot = base.robot_info_arrays()
        for key in _ROBOT_KEYS:
            out[row, k] = robot[key]
            row += 1
        if self.shield_method is None:
            return
        applied = getattr(copy, "last_applied", None)
        out[len(self._info_keys) - 1, k] = (np.linalg.norm(applied, axis=1)
                                            if moved and applied is not None else 0.0)
        if shield is not None:
            cost = _ROBOT_KEYS.index("cost") + len(_TEAM_KEYS)
            out[cost, k] += shield[INFO_KEYS.index("shield_corrected")]
            out[row:row + len(INFO_KEYS), k] = shield
            return
        if rep is None:
            for v in neutral_info().values():
                out[row, k] = v
                row += 1
            return
        out[_ROBOT_KEYS.index("cost") + len(_TEAM_KEYS), k] += rep.corrected
        for v in rep.robot_info_arrays(base.world.groups).values():
            out[row, k] = v
            row += 1

    def _pack(self, obs: np.ndarray, infos: np.ndarray, reward=None, done=None,
              state=None) -> TensorDict:
        """The output TensorDict of B copies (obs (B, N, dim), infos (keys, B, N))."""
        b = self.batch_size
        if self.info_level == "basic":
            for key in _DIAGNOSTICS:
                infos[self._info_keys.index(key)] = np.nan
        self._last_infos = infos
        obs_t = torch.from_numpy(obs)
        info_t = torch.from_numpy(infos)
        root: dict = {}
        for name, members in self.group_map.items():
            whole = len(members) == self.num_robots
            idx = slice(None) if whole else torch.as_tensor(members)
            shape = torch.Size((*b, len(members)))
            rows = (info_t if whole else info_t[:, :, idx]).unbind(0)  # one view per key
            group = {"observation": obs_t if whole else obs_t[:, idx],
                     "info": _tensordict(dict(zip(self._info_keys, rows, strict=True)), shape)}
            if reward is not None:
                group["reward"] = torch.from_numpy(reward[:, members, None].astype(np.float32))
            if done is not None:
                d = torch.from_numpy(done)[:, None, None].expand(-1, len(members), 1)
                group.update(done=d.clone(), terminated=torch.zeros_like(d),
                             truncated=d.clone())
            root[name] = _tensordict(group, shape)
        if done is not None:
            d = torch.from_numpy(done)[:, None]
            root.update(done=d.clone(), terminated=torch.zeros_like(d), truncated=d.clone())
        if state is not None:
            root["state"] = torch.from_numpy(state)
        td = _tensordict(root, b)
        return td.to(self.device) if self.device != _CPU else td

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(len(self._copies), -1).any(-1).cpu().numpy()
        if self._touched:
            self._reload()
        obs, infos = self._new_arrays()
        last = self._last_infos
        adv = self.batch_advance
        states, fresh = [], []
        for k, copy in enumerate(self._copies):
            base = copy.unwrapped
            if last is not None and mask is not None and not mask[k] \
                    and base.world is not None:  # it goes on: the outputs of its last step
                obs[k] = adv.obs[k] if adv is not None and adv.behind[k] else base._obs
                infos[:, k] = last[:, k]
                if self.return_state:
                    self._sync(k)
                    states.append(base.state())
                continue
            self._sync(k)
            fresh.append(k)
            if self.episode_lengths is not None:
                lo, hi = self.episode_lengths
                base.max_cycles = int(self._length_rngs[k].integers(lo, hi + 1))
            copy.reset(seed=self._seeds[k])
            self._seeds[k] = None
            obs[k] = base._obs
            if self.batch_shield is not None:
                self.batch_shield.reset_infos(k)
                self._fill_infos(infos, k, copy, None, self.batch_shield.shield_infos[:, k],
                                 moved=False)
            else:
                self._fill_infos(infos, k, copy, getattr(copy, "last_report", None),
                                 moved=False)
            if self.return_state:
                states.append(base.state())
        if adv is not None and adv.applies():
            for k in fresh:
                adv.load(k)
        return self._pack(obs, infos, state=np.stack(states) if states else None)

    def _new_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Fresh output arrays: observations (B, N, dim) and infos (keys, B, N) float32."""
        b, n = len(self._copies), self.num_robots
        dim = self._copies[0].unwrapped.obs_layout.dim
        return (np.empty((b, n, dim), dtype=np.float32),
                np.empty((len(self._info_keys), b, n), dtype=np.float32))

    def _group_action(self, tensordict: TensorDictBase, name: str, count: int) -> np.ndarray:
        """The group's actions (B, count, action_dim) as numpy, or an :class:`InputError`
        naming the key and the shape it must have."""
        a = tensordict.get((name, "action"), None)
        want = (len(self._copies), count, self._action_dim)
        if a is None:
            keys = [(g, "action") for g in self.group_map]
            raise InputError(f"the tensordict has no {(name, 'action')}; this env's action keys "
                             f"are {keys} (group_map={list(self.group_map)})")
        if tuple(a.shape) != want:
            raise InputError(f"{(name, 'action')} must have shape {want}, got "
                             f"{tuple(a.shape)}")
        return a.detach().cpu().numpy()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        _threads_like_torch()
        if self._touched:
            self._reload()
        n = self.num_robots
        actions = np.empty((len(self._copies), n, self._action_dim))
        for name, members in self.group_map.items():
            actions[:, members] = self._group_action(tensordict, name, len(members))
        obs, infos = self._new_arrays()
        reward = np.empty((len(self._copies), n))
        done = np.zeros(len(self._copies), dtype=bool)
        states = []
        if self.batch_shield is not None and self.batch_shield.applies():
            _check_finite(actions)
            u_hat = self._velocities(actions)
            adv = self.batch_advance
            adv = adv if adv is not None and adv.applies() else None
            if adv is None:  # each copy's env advances by itself
                self._sync()
            olist, reward, done, _ = self.batch_shield.step(u_hat, advance=adv)
            shield = self.batch_shield.shield_infos
            if adv is not None:
                return self._pack_advanced(adv, olist, reward, done, infos, shield)
            self._sync()
            for k, copy in enumerate(self._copies):
                obs[k] = olist[k]
                self._fill_infos(infos, k, copy, None, shield[:, k])
                if self.return_state:
                    states.append(copy.unwrapped.state())
            return self._pack(obs, infos, reward, done,
                              np.stack(states) if states else None)
        adv = self.batch_advance
        if self.shield_method is None and adv is not None and adv.applies():
            _check_finite(actions)
            adv.check_can_step()
            adv.advance(self._velocities(actions), np.ones(len(self._copies), dtype=bool))
            return self._pack_advanced(adv, [None] * len(self._copies), adv.rew, adv.trunc,
                                       infos, None)
        self._sync()  # each copy steps by itself
        for k, copy in enumerate(self._copies):
            a = from_array(actions[k], n, self._action_dim)
            u_hat = (copy.unwrapped.action_array_to_velocity(a) if self._through_nominal
                     else to_velocity(a, self._u_max, self._scale))
            if self.shield_method is None:
                o, r, t = copy.advance(u_hat)
                rep = None
            else:
                o, r, t, rep = copy.step_array(u_hat)
                if self.batch_shield is not None:  # copies the compiled step does not batch
                    self.batch_shield.record(k, rep)
            obs[k], reward[k], done[k] = o, r, t
            self._fill_infos(infos, k, copy, rep)
            if self.return_state:
                states.append(copy.unwrapped.state())
        return self._pack(obs, infos, reward, done,
                          np.stack(states) if states else None)

    def _velocities(self, actions: np.ndarray) -> np.ndarray:
        """The copies' commands (B, N, 2) m/s of validated ``actions`` (B, N, dim): through each
        copy's nominal controller (:attr:`actions_through_nominal` of the env), else one
        compiled clip."""
        if self._through_nominal:
            adv = self.batch_advance
            if adv is not None and adv.nominal is not None and adv.applies():
                return adv.nominal.velocities(actions)  # every copy's controller at once
            self._sync()
            return np.stack([c.unwrapped.action_array_to_velocity(actions[k])
                             for k, c in enumerate(self._copies)])
        return to_velocity(actions, self._u_max, self._scale)

    def _pack_advanced(self, adv, olist, reward, done, infos, shield) -> TensorDict:
        """The output of a step that :class:`BatchAdvance` did for the copies whose
        ``olist[k]`` is None (the others took their wrapper's Python path and hold their
        results there): its observation, reward, done and info rows, the shield's rows (the
        kernel's cost already counts the shield's corrected robots) and the applied speed."""
        obs = adv.obs.copy()
        rew = np.array(adv.rew)
        trunc = np.array(adv.trunc)
        rows = len(adv.info)
        infos[:rows] = adv.info
        slow = [k for k, o in enumerate(olist) if o is not None]
        for k in slow:
            obs[k], rew[k], trunc[k] = olist[k], reward[k], done[k]
        if shield is not None and self.batch_shield is not None:
            infos[rows:rows + len(shield)] = shield
            infos[-1] = np.linalg.norm(self.batch_shield.applied, axis=2)
            for k in slow:
                self._fill_infos(infos, k, self._copies[k], None, shield[:, k])
        return self._pack(obs, infos, rew, trunc, adv.states() if self.return_state else None)

    def close(self, *, raise_if_closed: bool = True) -> None:  # noqa: D102 - EnvBase's
        for copy in self._copies:
            copy.close()
        if self.prefetch is not None:
            self.prefetch.close()
        try:
            super().close(raise_if_closed=raise_if_closed)
        except TypeError:  # torchrl < 0.12: close() takes no argument
            super().close()

    def __repr__(self) -> str:
        return (f"LOSCoordinationEnv(num_envs={len(self._copies)}, num_robots={self.num_robots},"
                f" shield={self.shield_method!r}, groups={list(self.group_map)})")


