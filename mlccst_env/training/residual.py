"""Residual policy learning: the env action is the scripted command plus a learned residual.

Residual policy learning (Silver et al. 2018, arXiv 1812.06298; Johannink et al. 2019,
arXiv 1812.03201) starts from a hand-written controller and learns only a correction to it:

    a_i = clip(s_i + r_i, -1, 1)

with ``s_i`` the scripted :class:`~mlccst_env.agents.TaskPolicy` command of robot i as an env
action (``u / u_max``; the observation's last two entries, ``scripted=True``) and ``r_i`` the
policy's output. The policy's last layer starts at zero (:func:`zero_output_layer`), so
training starts from the scripted policy itself (plus the exploration noise) instead of
relearning straight-line navigation. :func:`compose` is the one definition of the sum, used
by the training wrapper (:class:`ResidualActions`) and by
:class:`~mlccst_env.training.TrainedPolicy` at evaluation.
"""

from __future__ import annotations

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

__all__ = ["ResidualActions", "compose", "scripted_of", "zero_output_layer"]


def scripted_of(observations: np.ndarray) -> np.ndarray:
    """The scripted command (..., 2) of observations (..., dim) built with ``scripted=True``
    (the block is always the last one of the layout)."""
    return np.asarray(observations)[..., -2:]


def compose(residual: np.ndarray, scripted: np.ndarray) -> np.ndarray:
    """Env actions (..., dim) float32: ``clip(scripted + residual, -1, 1)``, the scripted
    command (..., 2) added to the first two entries (a third, the escape vote, is the
    residual's own)."""
    out = np.array(residual, dtype=np.float32)
    out[..., :2] += np.asarray(scripted, dtype=np.float32)
    return np.clip(out, -1.0, 1.0)


def zero_output_layer(policy) -> None:
    """Zero the weights and bias of an SB3 actor-critic policy's action layer (its
    ``action_net``), so its mean action is 0 for every observation."""
    net = policy.action_net
    net.weight.data.zero_()
    if net.bias is not None:
        net.bias.data.zero_()


class ResidualActions(BaseParallelWrapper):
    """Parallel wrapper whose actions are residuals: steps the env with
    :func:`compose` of each robot's residual and the scripted command its last observation
    showed (the env must be built with ``scripted=True``)."""

    def __init__(self, env):
        super().__init__(env)
        if not env.unwrapped.obs_layout.scripted:
            from ..errors import ConfigError

            raise ConfigError("ResidualActions needs an env built with scripted=True")
        self._index = {a: i for i, a in enumerate(env.possible_agents)}

    def step(self, actions):
        cmd = self.env.unwrapped.scripted_command
        if cmd is None:
            from ..errors import InputError

            raise InputError("step() called before reset()")
        out = {}
        for agent, a in actions.items():
            i = self._index.get(agent)
            out[agent] = a if i is None or a is None else compose(a, cmd[i])
        return self.env.step(out)
