"""SB3 callbacks: shield statistics and episode curve, learning from the applied action,
PPO loss records, and a tqdm progress bar.

They read the vec env's ``infos`` (``infos[slot]["train"]``, see
:class:`~mlccst_env.training.adapter.StepRecorder`), so they work the same whether the env
copies run in this process or in workers. Slot ``k * N`` (robot 0 of copy k) carries the
team's flags of copy k.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..errors import require
from ..experiments.workers import check_signals

__all__ = ["LearnFromApplied", "PenaltyRamp", "ProgressBar", "TrainingRecorder"]

if TYPE_CHECKING:  # pragma: no cover
    from stable_baselines3.common.callbacks import BaseCallback as _BaseCallback
    from stable_baselines3.common.policies import ActorCriticPolicy
    from tqdm.auto import tqdm as _Tqdm
else:
    _BaseCallback = require("stable_baselines3.common.callbacks", "train").BaseCallback

_LOSS_KEYS = ("loss", "policy_gradient_loss", "value_loss", "entropy_loss", "approx_kl",
              "clip_fraction", "explained_variance", "std")


def _applied(infos, key: str = "applied") -> np.ndarray:
    """Applied velocities (m/s; ``key="applied_action"``: as env actions) (slots, 2) float64
    from the step's infos."""
    return np.stack([np.asarray(info["train"][key], dtype=float) for info in infos])


class TrainingRecorder(_BaseCallback):
    """Shield statistics, episode returns and PPO losses of one training run.

    :param num_robots: robots per copy N. :param n_envs: copies.

    After (or during) training: :attr:`shield` (``steps`` = team steps summed over copies,
    ``intervened``, ``fallbacks``, ``collisions``, ``disconnections``, ``status_counts``,
    ``max_applied_speed``), :attr:`episodes` (one record per finished episode of a copy:
    ``timesteps`` at its end, ``copy``, ``length``, ``return`` = the robots' mean return,
    ``interventions`` = steps of the episode the shield changed the action) and :attr:`updates`
    (per PPO update: ``timesteps`` and SB3's ``train/*`` values). Shield figures are written
    to TensorBoard under ``shield/`` at every rollout end.
    """

    def __init__(self, num_robots: int, n_envs: int):
        super().__init__()
        self.num_robots, self.n_envs = int(num_robots), int(n_envs)
        self.shield: dict[str, Any] = {
            "steps": 0, "intervened": 0, "fallbacks": 0, "collisions": 0,
            "disconnections": 0, "status_counts": {}, "max_applied_speed": 0.0}
        self.episodes: list[dict] = []
        self.updates: list[dict] = []
        self._ret = np.zeros(num_robots * n_envs)
        self._len = np.zeros(n_envs, dtype=int)
        self._ep_int = np.zeros(n_envs, dtype=int)
        self._n_updates = 0

    def _on_step(self) -> bool:
        check_signals()  # a Ctrl-C whose exception a finaliser dropped still stops training
        infos = self.locals["infos"]
        rewards = np.asarray(self.locals["rewards"], dtype=float)
        dones = np.asarray(self.locals["dones"], dtype=bool)
        n, s = self.num_robots, self.shield
        speed = float(np.max(np.linalg.norm(_applied(infos), axis=1)))
        s["max_applied_speed"] = max(s["max_applied_speed"], speed)
        self._ret += rewards
        for k in range(self.n_envs):
            info = infos[k * n]
            t = info["train"]
            s["steps"] += 1
            s["intervened"] += int(t["intervened"])
            s["fallbacks"] += int(t["fallback"])
            s["collisions"] += int(t["collided"])
            s["disconnections"] += int(t["disconnected"])
            status = t["status"]  # the step's (the flat shield_* keys may be the reset's)
            s["status_counts"][status] = s["status_counts"].get(status, 0) + 1
            self._len[k] += 1
            self._ep_int[k] += int(t["intervened"])
            if dones[k * n]:
                sl = slice(k * n, (k + 1) * n)
                self.episodes.append({"timesteps": int(self.num_timesteps), "copy": k,
                                      "length": int(self._len[k]),
                                      "return": float(self._ret[sl].mean()),
                                      "interventions": int(self._ep_int[k])})
                self._ret[sl] = 0.0
                self._len[k] = 0
                self._ep_int[k] = 0
        return True

    def shield_summary(self) -> dict:
        """:attr:`shield` plus the fractions per team step."""
        s = dict(self.shield, status_counts=dict(self.shield["status_counts"]))
        steps = max(s["steps"], 1)
        for key in ("intervened", "fallbacks", "collisions", "disconnections"):
            s[f"{key}_fraction"] = s[key] / steps
        return s

    def _capture_update(self) -> None:
        n_updates = int(getattr(self.model, "_n_updates", 0))
        if n_updates == self._n_updates:
            return
        self._n_updates = n_updates
        values = self.logger.name_to_value
        rec: dict[str, float] = {"timesteps": int(self.num_timesteps), "n_updates": n_updates}
        rec.update({k: float(values[f"train/{k}"]) for k in _LOSS_KEYS if f"train/{k}" in values})
        self.updates.append(rec)

    def _on_rollout_start(self) -> None:
        self._capture_update()  # the losses of the update that just ran (not yet dumped)

    def _on_rollout_end(self) -> None:
        s = self.shield_summary()
        for key in ("intervened_fraction", "fallbacks", "collisions", "disconnections"):
            self.logger.record(f"shield/{key}", s[key])
        if self.episodes:
            recent = self.episodes[-10 * self.n_envs:]
            self.logger.record("episode/team_return_mean", np.mean([e["return"] for e in recent]))

    def _on_training_end(self) -> None:
        self._capture_update()


class LearnFromApplied(_BaseCallback):
    """Store the shield's applied action (and its log-probability) in PPO's rollout buffer.

    SB3's ``collect_rollouts`` calls the callbacks after ``env.step`` and before
    ``rollout_buffer.add(obs, actions, ..., log_probs)``; this callback overwrites those two
    arrays in place (``self.locals["actions"]``, ``self.locals["log_probs"]``) with the applied
    action u* (as an env action, ``infos[slot]["train"]["applied_action"]``, the policy's own
    units) and ``log pi_old(u* | s)``. It depends on those local names of SB3's
    ``OnPolicyAlgorithm.collect_rollouts`` (tested in ``tests/test_training.py``).
    """

    def _on_step(self) -> bool:
        th = require("torch", "train")
        applied = _applied(self.locals["infos"], "applied_action")
        actions = self.locals["actions"]
        actions[...] = applied.reshape(actions.shape)  # float32 buffer, like SB3's own
        with th.no_grad():
            act = th.as_tensor(actions, device=self.model.device)
            policy = cast("ActorCriticPolicy", self.model.policy)
            _, log_prob, _ = policy.evaluate_actions(self.locals["obs_tensor"], act)
        self.locals["log_probs"].copy_(log_prob.reshape(self.locals["log_probs"].shape))
        return True


class PenaltyRamp(_BaseCallback):
    """Grow the shields' reward penalties linearly from 0 to their configured values over the
    first ``ramp`` timesteps, set at the start of every rollout (so one rollout has one
    weight). A policy that is charged for every correction from the first step learns that
    standing still is cheapest (measured: ``docs/training.md``); one that first learns to
    reach its target and is then charged learns to stop pushing against the shield.

    :param shields: the :class:`~mlccst_env.wrappers.MLCCSTShield` of every copy
        (in-process copies only). :param correction, intervention: the final weights.
    :param ramp: timesteps to reach them (> 0).
    """

    def __init__(self, shields: list, correction: float, intervention: float, ramp: int):
        super().__init__()
        self.shields, self.ramp = list(shields), max(int(ramp), 1)
        self.correction, self.intervention = float(correction), float(intervention)
        self.weight = 0.0

    def _set(self) -> None:
        self.weight = min(1.0, self.num_timesteps / self.ramp)
        for s in self.shields:
            s.correction_penalty = self.weight * self.correction
            s.intervention_penalty = self.weight * self.intervention

    def _on_training_start(self) -> None:
        self._set()

    def _on_rollout_start(self) -> None:
        self._set()

    def _on_step(self) -> bool:
        return True


class ProgressBar(_BaseCallback):
    """tqdm progress bar over timesteps, with the recent team return and intervention rate.

    (SB3's own ``progress_bar=True`` needs ``rich``; tqdm is already a dependency.)

    :param total: total timesteps. :param recorder: a :class:`TrainingRecorder` for the
        postfix (optional).
    """

    def __init__(self, total: int, recorder: TrainingRecorder | None = None):
        super().__init__()
        self.total, self.recorder = int(total), recorder
        self.bar: _Tqdm | None = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, unit="step", desc="PPO", dynamic_ncols=True)

    def _on_step(self) -> bool:
        if self.bar is not None:  # set by _on_training_start
            self.bar.update(self.training_env.num_envs)
        return True

    def _on_rollout_end(self) -> None:
        r = self.recorder
        if r is None or self.bar is None:
            return
        post = {"interv": f"{r.shield_summary()['intervened_fraction']:.2f}"}
        if r.episodes:
            post["ret"] = f"{np.mean([e['return'] for e in r.episodes[-10:]]):.1f}"
        self.bar.set_postfix(post, refresh=False)

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
