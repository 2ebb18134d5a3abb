"""SB3 callbacks: shield statistics and episode curve, learning from the applied action,
PPO loss records, and a tqdm progress bar.

They read the vec env's ``infos`` (``infos[slot]["train"]``, see
:class:`~mlccst_env.training.adapter.StepRecorder`), so they work the same whether the env
copies run in this process or in workers. Slot ``offsets[k]`` (robot 0 of copy k) carries
the team's flags of copy k.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..errors import require
from ..experiments.workers import check_signals
from .shield_totals import new_totals, summarize

__all__ = ["LearnFromApplied", "PIDLagrangian", "PenaltyRamp", "ProgressBar",
           "TrainingRecorder"]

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

    :param team_sizes: robots of each copy.

    After (or during) training: :attr:`shield` (``steps`` = team steps summed over copies,
    ``intervened``, ``fallbacks``, ``collisions``, ``disconnections``, ``status_counts``,
    ``max_applied_speed``), :attr:`episodes` (one record per finished episode of a copy:
    ``timesteps`` at its end, ``copy``, ``length``, ``return`` = the robots' mean return,
    ``interventions`` = steps of the episode the shield changed the action) and :attr:`updates`
    (per PPO update: ``timesteps`` and SB3's ``train/*`` values). Shield figures are written
    to TensorBoard under ``shield/`` at every rollout end.
    """

    def __init__(self, team_sizes):
        super().__init__()
        self.team_sizes = [int(n) for n in team_sizes]
        self.n_envs = len(self.team_sizes)
        self.offsets = np.concatenate([[0], np.cumsum(self.team_sizes)]).astype(int)
        n_envs = self.n_envs
        self.shield: dict[str, Any] = new_totals()
        self.episodes: list[dict] = []
        self.updates: list[dict] = []
        self._ret = np.zeros(int(self.offsets[-1]))
        self._len = np.zeros(n_envs, dtype=int)
        self._ep_int = np.zeros(n_envs, dtype=int)
        self._n_updates = 0

    def _on_step(self) -> bool:
        check_signals()  # a Ctrl-C whose exception a finaliser dropped still stops training
        infos = self.locals["infos"]
        rewards = np.asarray(self.locals["rewards"], dtype=float)
        dones = np.asarray(self.locals["dones"], dtype=bool)
        s, off = self.shield, self.offsets
        speed = float(np.max(np.linalg.norm(_applied(infos), axis=1)))
        s["max_applied_speed"] = max(s["max_applied_speed"], speed)
        self._ret += rewards
        for k in range(self.n_envs):
            info = infos[off[k]]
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
            if dones[off[k]]:
                sl = slice(off[k], off[k + 1])
                self.episodes.append({"timesteps": int(self.num_timesteps), "copy": k,
                                      "num_robots": self.team_sizes[k],
                                      "length": int(self._len[k]),
                                      "return": float(self._ret[sl].mean()),
                                      "interventions": int(self._ep_int[k])})
                self._ret[sl] = 0.0
                self._len[k] = 0
                self._ep_int[k] = 0
        return True

    def state(self) -> dict:
        """What a resumed run needs to continue the records (JSON-able)."""
        return {"shield": self.shield, "episodes": self.episodes, "updates": self.updates}

    def load_state(self, state: dict) -> None:
        self.shield = dict(state["shield"])
        self.episodes = list(state["episodes"])
        self.updates = list(state["updates"])

    def shield_summary(self) -> dict:
        """:attr:`shield` plus the fractions per team step."""
        return summarize(self.shield)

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


class PIDLagrangian(_BaseCallback):
    """Hold the fraction of corrected robot-steps at ``limit`` with a PID Lagrange multiplier
    (Stooke, Achiam and Abbeel, "Responsive Safety in Reinforcement Learning by PID Lagrangian
    Methods", ICML 2020).

    The cost of a robot-step is 1 when the shield changed that robot's command
    (``infos[slot]["train"]["corrected"]``). After each rollout, with ``J`` its mean cost and
    ``e = J - limit``: ``I = max(0, I + K_i e)``, ``lambda = max(0, K_p e + I + K_d (e -
    e_prev))``; the next rollout's reward pays ``-lambda`` per corrected robot-step, through
    the shields' ``intervention_penalty`` (so the multiplier replaces the hand-set weight and
    its ramp: it is 0 while the policy learns the task and grows only while the cost is above
    the limit). :attr:`history` holds ``(timesteps, cost, lambda)`` per rollout.

    :param shields: the :class:`~mlccst_env.wrappers.MLCCSTShield` of every copy (in-process).
    :param limit: the target fraction in [0, 1]. :param gains: ``(K_p, K_i, K_d)``.
    """

    def __init__(self, shields: list, limit: float, gains=(1.0, 0.05, 0.0)):
        super().__init__()
        self.shields, self.limit = list(shields), float(limit)
        self.kp, self.ki, self.kd = (float(g) for g in gains)
        self.integral = 0.0
        self.multiplier = 0.0
        self._prev_error: float | None = None
        self._cost = 0.0
        self._count = 0
        self.history: list[dict] = []

    def _set(self) -> None:
        for s in self.shields:
            s.intervention_penalty = self.multiplier

    def _on_training_start(self) -> None:
        self._set()

    def _on_rollout_start(self) -> None:
        self._cost, self._count = 0.0, 0
        self._set()

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        self._cost += sum(float(info["train"]["corrected"]) for info in infos)
        self._count += len(infos)
        return True

    def _on_rollout_end(self) -> None:
        if not self._count:
            return
        cost = self._cost / self._count
        error = cost - self.limit
        self.integral = max(0.0, self.integral + self.ki * error)
        de = 0.0 if self._prev_error is None else error - self._prev_error
        self._prev_error = error
        self.multiplier = max(0.0, self.kp * error + self.integral + self.kd * de)
        self.history.append({"timesteps": int(self.num_timesteps), "cost": cost,
                             "lambda": self.multiplier})
        self.logger.record("lagrangian/cost", cost)
        self.logger.record("lagrangian/lambda", self.multiplier)

    def state(self) -> dict:
        """What a resumed run needs to continue the multiplier."""
        return {"integral": self.integral, "multiplier": self.multiplier,
                "prev_error": self._prev_error, "history": list(self.history)}

    def load_state(self, state: dict) -> None:
        self.integral = float(state["integral"])
        self.multiplier = float(state["multiplier"])
        self._prev_error = state["prev_error"]
        self.history = list(state["history"])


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

        self.bar = tqdm(total=self.total, initial=int(self.num_timesteps), unit="step",
                        desc="PPO", dynamic_ncols=True)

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
