"""The env copies of one training run, stepped in this process on arrays.

:class:`InProcessCopies` is what :func:`~mlccst_env.training.adapter.make_vec_env` uses when
the copies run in the training process (``num_cpus`` 0 or 1, the default). It has exactly the
semantics of SuperSuit's ``pettingzoo_env_to_vec_env_v1`` (a Markov vector env per copy)
concatenated by ``concat_vec_envs_v1`` (``tests/test_training.py`` compares the two step by
step): slot ``offset_k + i`` is robot i of copy k (``offset_k = k N`` when every copy has N
robots; copies may differ in size, ``TrainConfig.mixed_sizes``); a copy whose agents are all
done gets
``infos[slot]["terminal_observation"]``, is reset at once, returns the reset observations,
and its step infos are merged under the reset infos. What it leaves out is the cost of the
generic route: per step SuperSuit iterates the action space into a list, rebuilds every
observation from the agents' dict through gymnasium's space-generic ``concatenate`` and
packs rewards and flags from dicts (about 40 % of the env side of a PPO step at N = 8,
``benchmarks/bench_ppo.py``); here observations are the env's own (N, dim) array.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["InProcessCopies"]


class InProcessCopies:
    """Gymnasium-style vector env over parallel-env copies (``StepRecorder`` stacks).

    :param factories: one callable per copy returning its parallel env (each a
        :class:`~mlccst_env.training.adapter.StepRecorder` over a shielded
        ``los_coordination`` env).
    """

    def __init__(self, factories: Sequence[Callable]):
        self.copies = [f() for f in factories]
        first = self.copies[0]
        self.copy_agents = [list(c.possible_agents) for c in self.copies]
        #: robots of each copy, and the first slot of each copy (plus the total)
        self.team_sizes = [len(a) for a in self.copy_agents]
        self.offsets = np.concatenate([[0], np.cumsum(self.team_sizes)]).astype(int)
        self.num_envs = int(self.offsets[-1])
        self.observation_space = first.observation_space(self.copy_agents[0][0])
        self.action_space = first.action_space(self.copy_agents[0][0])
        for c, agents in zip(self.copies, self.copy_agents, strict=True):
            if c.observation_space(agents[0]).shape != self.observation_space.shape:
                raise ValueError("every env copy must have the same observation size")
        self._obs_dtype = self.observation_space.dtype

    @property
    def num_robots(self) -> int:
        """Robots per copy (the same in every copy; else see :attr:`team_sizes`)."""
        if len(set(self.team_sizes)) != 1:
            raise AttributeError("the copies differ in size; use team_sizes")
        return self.team_sizes[0]

    def shields(self) -> list:
        """The :class:`~mlccst_env.wrappers.MLCCSTShield` of every copy."""
        return [c.shield for c in self.copies]

    def _reset_copy(self, k: int, seed=None, options=None) -> tuple[np.ndarray, list[dict]]:
        agents = self.copy_agents[k]
        obs, infos = self.copies[k].reset(seed=seed, options=options)
        return (np.stack([obs[a] for a in agents]).astype(self._obs_dtype, copy=False),
                [infos.get(a, {}) for a in agents])

    def reset(self, seed=None, options=None):
        """Reset every copy (copy k with ``seed + k`` when a seed is given)."""
        obs, infos = [], []
        for k in range(len(self.copies)):
            o, i = self._reset_copy(k, None if seed is None else seed + k, options)
            obs.append(o)
            infos.extend(i)
        return np.concatenate(obs), infos

    def step(self, actions):
        """Actions (slots, 2) -> ``(obs (slots, dim), rewards (slots,) float32, terminations,
        truncations (slots,) uint8, infos (slots dicts))``."""
        actions = np.asarray(actions)
        obs_out, rew_out, term_out, trunc_out, info_out = [], [], [], [], []
        for k, copy in enumerate(self.copies):
            agents, n = self.copy_agents[k], self.team_sizes[k]
            a = actions[self.offsets[k]:self.offsets[k + 1]]
            obs, rew, term, trunc, infos = copy.step(dict(zip(agents, a, strict=True)))
            terms = np.fromiter((term.get(x, False) for x in agents), dtype=np.uint8, count=n)
            truncs = np.fromiter((trunc.get(x, False) for x in agents), dtype=np.uint8,
                                 count=n)
            rews = np.fromiter((rew.get(x, 0) for x in agents), dtype=np.float32, count=n)
            step_infos = [infos.get(x, {}) for x in agents]
            if (terms | truncs).all():
                for x, info in zip(agents, step_infos, strict=True):
                    info["terminal_observation"] = obs[x]
                o, reset_infos = self._reset_copy(k)
                step_infos = [{**i, **r} for i, r in zip(step_infos, reset_infos, strict=True)]
            else:
                o = np.stack([obs[x] for x in agents]).astype(self._obs_dtype, copy=False)
            obs_out.append(o)
            rew_out.append(rews)
            term_out.append(terms)
            trunc_out.append(truncs)
            info_out.extend(step_infos)
        return (np.concatenate(obs_out), np.concatenate(rew_out), np.concatenate(term_out),
                np.concatenate(trunc_out), info_out)

    def close(self) -> None:
        for c in self.copies:
            c.close()
