"""Typed, validated configuration of one rollout (:class:`RolloutConfig`).

A config is everything needed to rerun an episode: ``summary.json`` stores
:meth:`RolloutConfig.to_dict` under ``"config"`` and :meth:`RolloutConfig.from_dict` rebuilds it
(an unknown key is an error). Output options (animation, snapshots) live here too so the rerun
writes the same files; they never change the numbers.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

from .. import validation as V
from ..errors import ConfigError
from ..shield.params import METHODS, ShieldParams, split_params
from ..world import DYNAMICS, WorldLimits

__all__ = ["SCRIPTED_POLICIES", "RolloutConfig", "parse_param", "parse_snapshots"]

#: the package's scripted nominal controllers a rollout can run by name (``policy``)
SCRIPTED_POLICIES = ("scripted", "escape")

_TYPES = {"float": float, "int": int, "str": str, "bool": bool}


@dataclass(frozen=True)
class RolloutConfig(V.ConfigMixin):
    """One episode of the nominal task policy through one shield method.

    :param scenario: built-in scenario name (``"paper"``) or a TOML file path.
    :param num_robots: team size N (``None``: the scenario's own count); at least one robot
        per subgroup, so N >= 4 for the built-ins ``paper`` and ``scale`` (the scenario says
        its minimum when loaded).
    :param method: ``"mlccst"``, ``"fixed"``, ``"mccst"`` or ``"none"``.
    :param dynamics: ``"single_integrator"`` or ``"unicycle"``.
    :param steps: number of control steps T >= 1.
    :param seed: seed of the env's start-state generator (an integer >= 0).
    :param params: overrides of :class:`~mlccst_env.world.WorldLimits` (they go to the env,
        so the world and the filter agree) and of :class:`~mlccst_env.shield.ShieldParams`
        (they go to the shield), in one mapping, e.g. ``{"r_comm": 0.6, "solver": "osqp"}``.
    :param save_trajectory: also write ``trajectory.npz`` (docs/design.md).
    :param animation: write ``rollout.gif`` (and ``rollout.mp4`` if imageio-ffmpeg is installed).
    :param frame_stride: render every ``frame_stride``-th step into the animation (plus t = 0
        and t = T).
    :param frame_width: animation/snapshot width in pixels (height follows the workspace).
    :param fps: animation frame rate.
    :param snapshots: steps (0..T) written as ``snapshot_tNNNN.png``.
    :param policy: the scripted nominal controller when the caller gives no policy object:
        ``"scripted"`` (the plain :class:`~mlccst_env.agents.TaskPolicy`, the paper's) or
        ``"escape"`` (:class:`~mlccst_env.agents.EscapePolicy`, which leaves the shield's
        deadlocks).
    """

    config_kind = "rollout config"

    scenario: str = "paper"
    num_robots: int | None = None
    method: str = "mlccst"
    dynamics: str = "single_integrator"
    steps: int = 1500
    seed: int = 0
    params: dict = field(default_factory=dict)
    save_trajectory: bool = False
    animation: bool = True
    frame_stride: int = 10
    frame_width: int = 640
    fps: int = 15
    snapshots: tuple = ()
    policy: str = "scripted"

    def __post_init__(self):
        if not isinstance(self.scenario, (str, os.PathLike)):
            raise ConfigError(f"scenario must be a name or a file path, got {self.scenario!r}")
        object.__setattr__(self, "scenario", str(self.scenario))
        if not isinstance(self.params or {}, dict):
            raise ConfigError(f"params must be a dict of parameters, got {self.params!r}")
        object.__setattr__(self, "params", dict(self.params or {}))
        snaps = self.snapshots
        if isinstance(snaps, (str, bytes)) or not isinstance(snaps, (list, tuple)) or \
                not all(V.is_int(t) for t in snaps):
            raise ConfigError(f"snapshots must be a list of step numbers, got {snaps!r}")
        object.__setattr__(self, "snapshots", tuple(int(s) for s in snaps))
        V.choice("", "method", self.method, METHODS)
        V.choice("", "dynamics", self.dynamics, DYNAMICS)
        V.choice("", "policy", self.policy, SCRIPTED_POLICIES)
        if self.num_robots is not None:
            V.integer("", "num_robots", self.num_robots, low=2)
        for name, low in (("steps", 1), ("frame_stride", 1), ("frame_width", 64), ("fps", 1)):
            V.integer("", name, getattr(self, name), low=low)
        V.integer("", "seed", self.seed, low=0, high=2**63 - 1)
        V.boolean("", "save_trajectory", self.save_trajectory)
        V.boolean("", "animation", self.animation)
        bad = [s for s in self.snapshots if not 0 <= s <= self.steps]
        if bad:
            raise ConfigError(f"snapshot steps {bad} are outside 0..{self.steps}")
        split_params(self.params)  # unknown names fail here, before any work

    def split_params(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """(world-limit overrides for the env, shield knobs for the wrapper)."""
        return split_params(self.params)

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> RolloutConfig:
        """The config stored in a ``summary.json`` (its ``"config"``) or a bare config JSON.

        :raises ConfigError: a missing or unreadable file, invalid JSON, or JSON that is not
            an object / holds a bad config; the message names the file.
        """
        from .records import read_json

        data = read_json(path, "config file")
        if isinstance(data, dict) and "config" in data:
            data = data["config"]
        if not isinstance(data, dict):
            raise ConfigError(f"config file {str(path)!r} must hold a JSON object (a "
                              f"summary.json or its 'config'), got a {_json_type(data)}")
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"config file {str(path)!r}: {exc}") from None


def _json_type(v) -> str:
    return {list: "list", str: "string", int: "number", float: "number", bool: "boolean",
            type(None): "null"}.get(type(v), type(v).__name__)


def parse_param(text: str) -> tuple[str, Any]:
    """Parse ``"name=value"`` into a typed world-limit or shield override (``"r_comm=0.6"``)."""
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    if not sep or not name:
        raise ConfigError(f"parameter must look like NAME=VALUE, got {text!r}")
    fields = {f.name: f for cls in (WorldLimits, ShieldParams) for f in dataclasses.fields(cls)}
    if name not in fields:
        raise ConfigError(f"unknown parameter {name!r}; world limits: "
                          f"{', '.join(WorldLimits.field_names())}; shield parameters: "
                          f"{', '.join(ShieldParams.field_names())}")
    kind = _TYPES.get(str(fields[name].type), str)
    try:
        if kind is bool:
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return name, raw.lower() in ("true", "1", "yes")
        return name, kind(raw)
    except ValueError:
        raise ConfigError(
            f"parameter {name} expects a {kind.__name__}, got {raw!r}") from None


def parse_snapshots(text: str) -> tuple[int, ...]:
    """Parse ``"1,700,1500"`` into ``(1, 700, 1500)``."""
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise ConfigError(
            f"--snapshots expects comma-separated step numbers like 1,700,1500, got {text!r}"
        ) from None
