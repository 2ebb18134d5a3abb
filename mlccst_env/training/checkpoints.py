"""Checkpoints a training run can resume from: :class:`Checkpointer`, :func:`latest_checkpoint`.

Every ``freq`` timesteps, ``checkpoints/ppo_<t>_steps.zip`` (the SB3 model, as SB3's own
``CheckpointCallback`` names it; RLlib: the folder ``rllib_<t>_steps/``; TorchRL:
``torchrl_<t>_steps.pt``, networks, optimiser and value normaliser in one ``torch.save``) and
``checkpoints/state_<t>.json`` (what the run's callbacks know: shield statistics, episode
curve, PPO losses, the Lagrange multiplier) are written, the model first and each
atomically, so the newest pair with both files is always complete.

:func:`latest_checkpoint` needs no backend's packages; :class:`Checkpointer` is an SB3
callback (the ``train`` extra).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ConfigError, InputError, MissingDependencyError, require
from ..experiments.records import atomic_path, read_json, write_json

if TYPE_CHECKING:  # pragma: no cover
    from stable_baselines3.common.callbacks import BaseCallback as _BaseCallback
else:
    try:
        _BaseCallback = require("stable_baselines3.common.callbacks", "train").BaseCallback
    except MissingDependencyError:  # the torchrl backend needs only latest_checkpoint
        class _BaseCallback:
            def __init__(self, *args, **kwargs):
                require("stable_baselines3.common.callbacks", "train")

__all__ = ["Checkpointer", "damaged", "latest_checkpoint", "read_state"]

#: a checkpoint's model: SB3's ``ppo_<t>_steps.zip``, RLlib's ``rllib_<t>_steps/`` folder or
#: TorchRL's ``torchrl_<t>_steps.pt``
_MODEL = re.compile(r"(?:ppo_(\d+)_steps\.zip|rllib_(\d+)_steps|torchrl_(\d+)_steps\.pt)$")


def latest_checkpoint(folder: str | Path) -> tuple[int, Path, Path] | None:
    """``(timesteps, model, state json)`` of the newest complete checkpoint in ``folder``
    (either backend's), or ``None``."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    found = []
    for p in folder.iterdir():
        m = _MODEL.match(p.name)
        if not m or (p.is_dir() != (m.group(2) is not None)):
            continue
        t = m.group(1) or m.group(2) or m.group(3)
        state = folder / f"state_{t}.json"
        if state.is_file():
            found.append((int(t), p, state))
    return max(found) if found else None


def damaged(last: tuple[int, Path, Path], why: str) -> InputError:
    """The error for the checkpoint ``last`` (:func:`latest_checkpoint`'s triple) that a run
    cannot resume from, saying what to do; returned, for the caller to raise."""
    return InputError(f"cannot resume from checkpoint {last[1]}: {why}; delete it and "
                      f"{last[2].name} to resume from the one before, or start again with "
                      f"--overwrite")


def read_state(path: str | Path) -> dict:
    """The callbacks' state saved beside a checkpoint (a JSON object, else a ConfigError
    naming the file)."""
    state = read_json(path, "checkpoint state")
    if not isinstance(state, dict):
        raise ConfigError(f"{Path(path).name} holds a JSON {type(state).__name__}, not an "
                          f"object")
    return state


class Checkpointer(_BaseCallback):
    """Save the model and the callbacks' state every ``freq`` timesteps (module docstring).

    :param folder: the ``checkpoints/`` directory. :param freq: timesteps between saves.
    :param state: a callable returning the JSON-able state to save with each model.
    """

    def __init__(self, folder: str | Path, freq: int, state):
        super().__init__()
        self.folder, self.freq, self.state = Path(folder), int(freq), state
        self._next = 0

    def _on_training_start(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        self._next = (self.num_timesteps // self.freq + 1) * self.freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self.save()
            self._next = (self.num_timesteps // self.freq + 1) * self.freq
        return True

    def save(self) -> Path:
        """Write one checkpoint now; returns the model's path."""
        t = int(self.num_timesteps)
        path = self.folder / f"ppo_{t}_steps.zip"
        with atomic_path(path) as tmp:  # tmp ends in .zip, so SB3 writes exactly there
            self.model.save(str(tmp))
        write_json(self.folder / f"state_{t}.json", self.state())
        return path
