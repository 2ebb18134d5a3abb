"""The training env of one copy as an RLlib ``MultiAgentEnv``: :class:`ShieldedMultiAgentEnv`.

Imports ``ray.rllib`` (the ``rllib`` extra); only :mod:`.rllib_backend` imports this module,
in the driver and in each Ray env runner (:func:`make_env` is the creator it registers).

The env is RLlib's own ``ParallelPettingZooEnv`` over :func:`~.adapter.make_parallel_env`
(``StepRecorder(MLCCSTShield(parallel_env(...)))``, exactly the copy the SB3 backend steps),
with three additions:

- **seeding by copy**: RLlib seeds sub-env i of env runner w with ``seed + w + i`` (so the
  copies of two runners overlap); the first seeded reset is mapped to copy
  ``k = (max(w, 1) - 1) * n_envs + i`` and seeded with ``seed + k``, as copy k of the SB3
  backend is, whatever the number of runners;
- **the records**: each step's ``infos[agent]["train"]`` (:class:`~.adapter.StepRecorder`) is
  counted into the shield figures and the episode records of the SB3 backend's
  ``TrainingRecorder`` (same keys, same definitions: team flags from robot 0, the robots'
  mean return, interventions per episode), which the driver collects with :meth:`drain`;
  the ``"train"`` entry is then dropped from the infos RLlib keeps;
- the agent order is the env's own (``ParallelPettingZooEnv`` builds it from a set).
"""

from __future__ import annotations

import numpy as np
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

from .adapter import make_parallel_env
from .config import TrainConfig
from .shield_totals import new_totals

__all__ = ["ShieldedMultiAgentEnv", "make_env"]




class ShieldedMultiAgentEnv(ParallelPettingZooEnv):
    """One training copy for RLlib (module docstring).

    :param config: the run's configuration (the env is ``make_parallel_env(config)``).
    :param seed: the run's base seed (RLlib's ``debugging(seed=...)``).
    :param worker_index: the env runner's index (0: the driver's local runner).
    """

    def __init__(self, config: TrainConfig, seed: int, worker_index: int = 0):
        super().__init__(make_parallel_env(config))
        self.possible_agents = list(self.par_env.possible_agents)
        self.agents = list(self.possible_agents)
        self.base_seed, self.worker_index = int(seed), int(worker_index)
        self.n_envs = int(config.n_envs)
        self.copy = max(self.worker_index - 1, 0) * self.n_envs
        self._shield = new_totals()
        self._episodes: list[dict] = []
        self._steps = 0  # robot-steps since the last drain
        self._ret = np.zeros(len(self.possible_agents))
        self._len = self._interventions = 0

    @property
    def shield(self):
        """The copy's :class:`~mlccst_env.wrappers.MLCCSTShield`."""
        return self.par_env.shield

    def reset(self, *, seed=None, options=None):
        if seed is not None:  # RLlib's first reset: seed + worker_index + vector index
            vector_index = int(seed) - self.base_seed - self.worker_index
            self.copy = max(self.worker_index - 1, 0) * self.n_envs + vector_index
            seed = self.base_seed + self.copy
        obs, infos = super().reset(seed=seed, options=options)
        self._ret[:] = 0.0
        self._len = self._interventions = 0
        return obs, infos

    def step(self, action_dict):
        obs, rew, term, trunc, infos = super().step(action_dict)
        agents = [a for a in self.possible_agents if a in infos]
        t = infos[agents[0]]["train"]  # the team's flags of the step (robot 0 carries them)
        s = self._shield
        s["steps"] += 1
        s["intervened"] += int(t["intervened"])
        s["fallbacks"] += int(t["fallback"])
        s["collisions"] += int(t["collided"])
        s["disconnections"] += int(t["disconnected"])
        s["status_counts"][t["status"]] = s["status_counts"].get(t["status"], 0) + 1
        speed = max(float(np.linalg.norm(infos[a]["train"]["applied"])) for a in agents)
        s["max_applied_speed"] = max(s["max_applied_speed"], speed)
        self._ret += [float(rew.get(a, 0.0)) for a in self.possible_agents]
        self._len += 1
        self._interventions += int(t["intervened"])
        self._steps += len(agents)
        for a in agents:
            del infos[a]["train"]
        if term["__all__"] or trunc["__all__"]:
            self._episodes.append({"steps": self._steps, "copy": self.copy,
                                   "num_robots": len(self.possible_agents),
                                   "length": self._len, "return": float(self._ret.mean()),
                                   "interventions": self._interventions})
        return obs, rew, term, trunc, infos

    def drain(self) -> dict:
        """The records since the last call (and clear them): ``copy``, ``steps``
        (robot-steps), ``episodes`` (each with ``steps``, the robot-steps of this copy since
        the last drain at its end) and ``shield`` (the figures' increments)."""
        out = {"copy": self.copy, "steps": self._steps, "episodes": self._episodes,
               "shield": self._shield}
        self._shield, self._episodes, self._steps = new_totals(), [], 0
        return out


def make_env(env_config) -> ShieldedMultiAgentEnv:
    """The env creator registered with ``ray.tune.registry.register_env``: ``env_config``
    holds ``config`` (``TrainConfig.to_dict()``) and ``seed``; RLlib's ``EnvContext`` adds
    the runner's ``worker_index``."""
    import torch

    config = TrainConfig.from_dict(env_config["config"])
    torch.set_num_threads(config.torch_threads)  # the env runner's forward passes
    return ShieldedMultiAgentEnv(config, seed=int(env_config["seed"]),
                                 worker_index=int(getattr(env_config, "worker_index", 0)))
