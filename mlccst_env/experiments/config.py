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

from ..errors import ConfigError
from ..shield.params import METHODS, ShieldParams

__all__ = ["DYNAMICS", "RolloutConfig", "parse_param", "parse_snapshots"]

DYNAMICS = ("single_integrator", "unicycle")
_TYPES = {"float": float, "int": int, "str": str, "bool": bool}


@dataclass(frozen=True)
class RolloutConfig:
    """One episode of the nominal task policy through one shield method.

    :param scenario: built-in scenario name (``"paper"``) or a TOML file path.
    :param num_robots: team size N >= 2 (``None``: the scenario's own count).
    :param method: ``"mlccst"``, ``"fixed"``, ``"mccst"`` or ``"none"``.
    :param dynamics: ``"single_integrator"`` or ``"unicycle"``.
    :param steps: number of control steps T >= 1.
    :param seed: seed of the env's start-state generator.
    :param params: :class:`~mlccst_env.shield.ShieldParams` overrides (e.g. ``{"r_comm": 0.6,
        "solver": "osqp"}``); they go to the env, so the world and the filter agree.
    :param save_trajectory: also write ``trajectory.npz`` (DESIGN.md section 5).
    :param animation: write ``rollout.gif`` (and ``rollout.mp4`` if imageio-ffmpeg is installed).
    :param frame_stride: render every ``frame_stride``-th step into the animation (plus t = 0
        and t = T).
    :param frame_width: animation/snapshot width in pixels (height follows the workspace).
    :param fps: animation frame rate.
    :param snapshots: steps (0..T) written as ``snapshot_tNNNN.png``.
    """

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

    def __post_init__(self):
        if not isinstance(self.scenario, (str, os.PathLike)):
            raise ConfigError(f"scenario must be a name or a file path, got {self.scenario!r}")
        object.__setattr__(self, "scenario", str(self.scenario))
        if not isinstance(self.params or {}, dict):
            raise ConfigError(f"params must be a dict of shield parameters, got {self.params!r}")
        object.__setattr__(self, "params", dict(self.params or {}))
        snaps = self.snapshots
        if isinstance(snaps, (str, bytes)) or not isinstance(snaps, (list, tuple)) or \
                not all(_is_int(t) for t in snaps):
            raise ConfigError(f"snapshots must be a list of step numbers, got {snaps!r}")
        object.__setattr__(self, "snapshots", tuple(int(s) for s in snaps))
        if self.method not in METHODS:
            raise ConfigError(f"unknown method {self.method!r}; choose from {', '.join(METHODS)}")
        if self.dynamics not in DYNAMICS:
            raise ConfigError(
                f"unknown dynamics {self.dynamics!r}; choose from {', '.join(DYNAMICS)}")
        if self.num_robots is not None and not (_is_int(self.num_robots) and self.num_robots >= 2):
            raise ConfigError(f"num_robots must be an integer >= 2, got {self.num_robots!r}")
        for name, low in (("steps", 1), ("frame_stride", 1), ("frame_width", 64), ("fps", 1)):
            v = getattr(self, name)
            if not (_is_int(v) and v >= low):
                raise ConfigError(f"{name} must be an integer >= {low}, got {v!r}")
        if not (_is_int(self.seed) and 0 <= self.seed < 2**63):
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name in ("save_trajectory", "animation"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        bad = [s for s in self.snapshots if not 0 <= s <= self.steps]
        if bad:
            raise ConfigError(f"snapshot steps {bad} are outside 0..{self.steps}")
        unknown = sorted(set(self.params) - set(ShieldParams.field_names()))
        if unknown:
            raise ConfigError(f"unknown shield parameter(s) {unknown}; known: "
                              f"{', '.join(ShieldParams.field_names())}")

    def replace(self, **changes) -> RolloutConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (inverse of :meth:`from_dict`)."""
        d = dataclasses.asdict(self)
        d["snapshots"] = list(self.snapshots)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RolloutConfig:
        """Rebuild from :meth:`to_dict` output; an unknown key raises :class:`ConfigError`."""
        if not isinstance(data, dict):
            raise ConfigError(f"a rollout config must be a JSON object, got {type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"unknown rollout config key(s) {unknown}; known: "
                              f"{', '.join(sorted(names))}")
        return cls(**data)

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


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def parse_param(text: str) -> tuple[str, Any]:
    """Parse ``"name=value"`` into a typed ShieldParams override (``"r_comm=0.6"``)."""
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    if not sep or not name:
        raise ConfigError(f"shield parameter must look like NAME=VALUE, got {text!r}")
    fields = {f.name: f for f in dataclasses.fields(ShieldParams)}
    if name not in fields:
        raise ConfigError(f"unknown shield parameter {name!r}; known: {', '.join(fields)}")
    kind = _TYPES.get(str(fields[name].type), str)
    try:
        if kind is bool:
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return name, raw.lower() in ("true", "1", "yes")
        return name, kind(raw)
    except ValueError:
        raise ConfigError(
            f"shield parameter {name} expects a {kind.__name__}, got {raw!r}") from None


def parse_snapshots(text: str) -> tuple[int, ...]:
    """Parse ``"1,700,1500"`` into ``(1, 700, 1500)``."""
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise ConfigError(
            f"--snapshots expects comma-separated step numbers like 1,700,1500, got {text!r}"
        ) from None
