"""Scenario files: :func:`scenario_from_dict` (the TOML table layout) and :func:`load_scenario`.

The format is docs/design.md "Scenario files (TOML)", with an optional per-subgroup
``start = [[x0, y0], [x1, y1]]`` box (where ``count`` robots are drawn; the workspace when
absent). ``[params]`` holds :class:`~mlccst_env.world.WorldLimits` overrides (``r_comm``,
``r_safe``, ``r_obs``, ``r_wall``, ``u_max``, ``dt``, ``spacing``); the filter's own knobs
(``gamma``, ``delta``, ...) belong to the shield, not to the world, and are refused here with a
message saying where they go.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, ScenarioError
from ..geometry import Obstacles
from ..world.limits import WorldLimits
from .builtin import BUILTIN, FILE_SCENARIOS, paper_scenario, scale_scenario, scenario_file
from .generate import MapGenerator, parse_random
from .spec import Behavior, Scenario, Subgroup, as_array, as_box

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["load_scenario", "scenario_from_dict", "scenario_source"]

_TOP_KEYS = {"name", "workspace", "dt", "params", "obstacles", "subgroups"}
_OBSTACLE_KEYS = {"vertices"}
_SUBGROUP_KEYS = {"behavior", "site", "radius", "count", "positions", "start"}
_KNOB_HINT = ("; the filter's own parameters (gamma, delta, solver, ...) go to the shield: "
              "MLCCSTShield(env, gamma=...) or `mlccst ... --param gamma=...`")


def _limits(values: Mapping[str, Any] | None, **overrides) -> WorldLimits:
    try:
        return WorldLimits.from_dict(values, **overrides)
    except ConfigError as exc:
        msg = str(exc)
        raise type(exc)(msg + _KNOB_HINT if msg.startswith("unknown") else msg) from None


def _check_keys(table: Any, allowed: set, where: str) -> None:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where} must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ScenarioError(f"unknown key {unknown[0]!r} in {where}; allowed: {sorted(allowed)}")


def scenario_from_dict(data: Mapping, source: str = "<dict>", **limit_overrides) -> Scenario:
    """Build a :class:`Scenario` from the TOML table layout (module docstring)."""
    _check_keys(data, _TOP_KEYS, "scenario")
    for key in ("workspace", "subgroups"):
        if key not in data:
            raise ScenarioError(f"{source}: missing required key {key!r}")
    name = str(data.get("name", Path(source).stem))
    workspace = as_box(data["workspace"], "workspace")
    table = data.get("params", {})
    limits = _file_limits(data, source, **limit_overrides)
    if "dt" in data:
        try:
            dt = WorldLimits(dt=data["dt"]).dt
        except ConfigError as exc:
            raise ScenarioError(f"{source}: dt: {exc}") from None
        if "dt" in table and abs(limits.dt - dt) > 1e-12:
            raise ScenarioError(f"{source}: dt = {dt} disagrees with params.dt = {limits.dt}")
        if "dt" not in limit_overrides:
            limits = limits.replace(dt=dt)
    obstacles_tbl = data.get("obstacles", [])
    if not isinstance(obstacles_tbl, list):
        raise ScenarioError(f"{source}: obstacles must be an array of tables ([[obstacles]])")
    polys = []
    for k, ob in enumerate(obstacles_tbl):
        _check_keys(ob, _OBSTACLE_KEYS, f"obstacles[{k}]")
        if "vertices" not in ob:
            raise ScenarioError(f"{source}: obstacles[{k}] is missing key 'vertices'")
        polys.append(as_array(ob["vertices"], f"obstacles[{k}].vertices", (None, 2)))
    obstacles = Obstacles.from_polygons(polys)
    subs_tbl = data["subgroups"]
    if not isinstance(subs_tbl, list) or not subs_tbl:
        raise ScenarioError(f"{source}: subgroups must be a non-empty array of tables")
    subs = [_subgroup(sg, f"subgroups[{k}]", source) for k, sg in enumerate(subs_tbl)]
    sc = Scenario(name, workspace, obstacles, tuple(subs), limits)
    given = [g.positions is not None for g in subs]
    if any(given):  # explicit positions are checked on load (connectivity too if all are)
        ids = np.flatnonzero(np.repeat(given, [g.count for g in subs]))
        x = np.concatenate([g.positions for g in subs if g.positions is not None])
        why = sc.check_positions(x, strict=False, robots=None if all(given) else ids)
        if why:
            raise ScenarioError(f"{source}: invalid start: {why}")
    return sc


def _subgroup(sg: Any, where: str, source: str) -> Subgroup:
    _check_keys(sg, _SUBGROUP_KEYS, where)
    for key in ("behavior", "site"):
        if key not in sg:
            raise ScenarioError(f"{source}: {where} is missing key {key!r}")
    try:
        behavior = Behavior(sg["behavior"])
    except ValueError:
        raise ScenarioError(
            f"{source}: {where}.behavior: unknown behavior {sg['behavior']!r}; expected one "
            f"of {[b.value for b in Behavior]}"
        ) from None
    site = as_array(sg["site"], f"{where}.site", (2,))
    pos = None
    if "positions" in sg:
        pos = as_array(sg["positions"], f"{where}.positions", (None, 2))
        if len(pos) == 0:
            raise ScenarioError(f"{source}: {where}.positions is empty")
    if pos is None and "count" not in sg:
        raise ScenarioError(f"{source}: {where} needs 'positions' or 'count'")
    count = sg.get("count", len(pos) if pos is not None else 0)
    if not isinstance(count, int) or isinstance(count, bool) or count < 1:
        raise ScenarioError(f"{source}: {where}.count must be an int >= 1, got {count!r}")
    if pos is not None and count != len(pos):
        raise ScenarioError(
            f"{source}: {where}.count = {count} but {len(pos)} positions are given"
        )
    radius = sg.get("radius")
    if behavior is Behavior.CIRCLE and radius is None:
        raise ScenarioError(f"{source}: {where} (circle) is missing key 'radius'")
    if behavior is Behavior.RENDEZVOUS and radius is not None:
        raise ScenarioError(f"{source}: {where}.radius is only valid for behavior 'circle'")
    if radius is not None and not (isinstance(radius, (int, float))
                                   and not isinstance(radius, bool) and 0 < radius < np.inf):
        raise ScenarioError(f"{source}: {where}.radius must be a finite number > 0, got "
                            f"{radius!r}")
    if pos is not None and "start" in sg:
        raise ScenarioError(f"{source}: {where} gives both 'positions' and 'start'; 'start' is "
                            f"the box 'count' robots are drawn in, so give one of them")
    start = as_box(sg["start"], f"{where}.start") if "start" in sg else None
    return Subgroup(behavior, site, count, radius, pos, start)


_GENERATOR_KEYS = {f.name for f in dataclasses.fields(MapGenerator)} - {"limits"} | {"seed"}
_PER_EPISODE = ("draws a new map at every reset: give it to parallel_env(scenario=...), or name "
                "one map with 'random:SEED' (a [generator] table with seed = SEED)")


def _file_limits(data: Mapping, source: str, **limit_overrides) -> WorldLimits:
    """The world limits of a scenario file's ``[params]`` table (with ``limit_overrides``),
    or :class:`ScenarioError` naming the file."""
    table = data.get("params", {})
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: params must be a table ([params]), got {table!r}")
    try:
        return _limits(dict(table), **limit_overrides)
    except ConfigError as exc:
        raise ScenarioError(f"{source}: [params]: {exc}") from None


def _generator(data: Mapping, source: str, num_robots: int | None,
               **limit_overrides) -> MapGenerator | Scenario:
    """A scenario file's ``[generator]`` table: the :class:`MapGenerator` of its knobs, or
    the map of its ``seed``."""
    _check_keys(data, {"name", "generator", "params"}, "scenario")
    table = data["generator"]
    _check_keys(table, _GENERATOR_KEYS, "[generator]")
    limits = _file_limits(data, source, **limit_overrides)
    knobs = {k: v for k, v in table.items() if k != "seed"}
    if num_robots is not None:
        knobs["num_robots"] = num_robots
    try:
        gen = MapGenerator(limits=limits, **knobs)
        seed = table.get("seed")
        return gen if seed is None else gen.generate(seed)
    except ConfigError as exc:
        raise ScenarioError(f"{source}: [generator]: {exc}") from None


def scenario_source(spec: str | Path | Scenario | MapGenerator, num_robots: int | None = None,
                    **limit_overrides) -> Scenario | MapGenerator:
    """What a scenario argument names: a :class:`Scenario` (everything
    :func:`load_scenario` takes, ``"random:SEED"`` included) or, for a new map per episode,
    a :class:`~mlccst_env.scenarios.MapGenerator` (``"random"``, a generator, or a scenario
    file whose ``[generator]`` table has no ``seed``); ``num_robots`` and ``limit_overrides``
    apply to both."""
    if isinstance(spec, MapGenerator):
        changes: dict[str, Any] = {}
        if num_robots is not None:
            changes["num_robots"] = num_robots
        if limit_overrides:
            changes["limits"] = _limits(spec.limits.to_dict(), **limit_overrides)
        return spec.replace(**changes) if changes else spec
    random, seed = parse_random(spec)
    if random:
        gen = MapGenerator(**({} if num_robots is None else {"num_robots": num_robots}),
                           limits=_limits(None, **limit_overrides))
        return gen if seed is None else gen.generate(seed)
    return _load(spec, num_robots, **limit_overrides)


def load_scenario(name_or_path: str | Path | Scenario, num_robots: int | None = None,
                  **limit_overrides) -> Scenario:
    """A built-in scenario by name, a generated map or a TOML scenario file.

    :param name_or_path: ``"paper"``, ``"scale"``, a shipped file's name (``"narrow_doors"``,
        ``"concave"``), ``"random:SEED"`` (:func:`~mlccst_env.scenarios.generate` with the
        default knobs), a path to a ``.toml`` file (a ``[generator]`` table in it names a
        generated map by its ``seed``), or a :class:`Scenario`.
    :param num_robots: override the robot count (split evenly over the subgroups); refused for
        scenarios with explicit positions (a generated map is drawn with it instead).
    :param limit_overrides: :class:`~mlccst_env.world.WorldLimits` fields to override
        (``r_comm=0.6``; an unknown name raises :class:`~mlccst_env.errors.ConfigError`).

    ``"random"`` (a new map per episode) is not one scenario: :func:`scenario_source` and
    ``parallel_env(scenario="random")`` take it.
    """
    src = scenario_source(name_or_path, num_robots, **limit_overrides)
    if isinstance(src, MapGenerator):
        raise ScenarioError(f"scenario {str(name_or_path)!r} {_PER_EPISODE}")
    return src


def _load(name_or_path: str | Path | Scenario, num_robots: int | None = None,
          **limit_overrides) -> Scenario | MapGenerator:
    """:func:`load_scenario` of everything but ``"random..."`` (which may be a generator)."""
    if isinstance(name_or_path, Scenario):
        sc = name_or_path
        if limit_overrides:
            sc = sc.with_limits(**_limits(sc.limits.to_dict(), **limit_overrides).to_dict())
        return sc if num_robots is None else sc.with_num_robots(num_robots)
    key = str(name_or_path)
    if "\n" in key:  # never a name or a path: the text of a scenario file
        first = key.strip().splitlines()[0] if key.strip() else ""
        raise ScenarioError(
            f"load_scenario: name_or_path is TOML text ({first[:40]!r}...), not a scenario "
            f"name or file; pass scenario_from_dict(tomllib.loads(text)), or write the text "
            f"to a .toml file and pass its path")
    if key in BUILTIN:
        limits = _limits(None, **limit_overrides)  # validates the names with the hint
        make = paper_scenario if key == "paper" else scale_scenario
        return make(num_robots, **{k: v for k, v in limits.to_dict().items()
                                   if k in limit_overrides})
    path = scenario_file(key) if key in FILE_SCENARIOS else Path(key)
    try:
        exists, is_file = path.exists(), path.is_file()
    except OSError as exc:  # a name too long for a path, ...
        raise ScenarioError(f"load_scenario: name_or_path {key[:60]!r} is neither a scenario "
                            f"name nor a usable file path ({exc.strerror or exc})") from None
    if path.suffix != ".toml" and not exists:
        raise ScenarioError(
            f"unknown scenario {key!r}: not a built-in ({', '.join(BUILTIN + FILE_SCENARIOS)}), "
            f"'random' / 'random:SEED' nor a TOML file"
        )
    if not is_file:
        what = "is a directory, not a TOML file" if exists else "does not exist"
        raise ScenarioError(f"scenario file {str(path)!r} {what}")
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario file {str(path)!r} is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8 by definition
        raise ScenarioError(
            f"scenario file {str(path)!r} is not UTF-8 text (byte {exc.object[exc.start]:#04x} "
            f"at offset {exc.start}); TOML files must be UTF-8, re-save it as UTF-8") from None
    except OSError as exc:
        raise ScenarioError(f"scenario file {str(path)!r} cannot be read: {exc}") from None
    try:
        if isinstance(data, Mapping) and "generator" in data:
            return _generator(data, str(path), num_robots, **limit_overrides)
        sc = scenario_from_dict(data, source=str(path), **limit_overrides)
    except ScenarioError as exc:
        msg = str(exc)
        raise ScenarioError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    return sc if num_robots is None else sc.with_num_robots(num_robots)
