"""Scenario -> TOML: :func:`scenario_to_dict` (the loader's table layout), :func:`scenario_to_toml`
and :func:`write_scenario`.

The file is the format of docs/design.md "Scenario files (TOML)" and reads back identically
with :func:`~mlccst_env.scenarios.load_scenario`: every number is written with Python's
``repr`` (the shortest text that parses to the same float), every world limit goes to
``[params]``, and a subgroup keeps its explicit ``positions`` or its ``count`` and ``start``
box. What TOML cannot say - the start sampler's ``max_tries`` and ``jitter`` - must have the
loader's defaults (200 and 0), or the export is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError
from .spec import Scenario

__all__ = ["scenario_to_dict", "scenario_to_toml", "write_scenario"]


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """The TOML table layout of ``sc`` (:func:`~mlccst_env.scenarios.scenario_from_dict` of
    it rebuilds ``sc``)."""
    if sc.max_tries != 200 or sc.jitter != 0.0:
        raise ScenarioError(f"scenario {sc.name!r} has max_tries={sc.max_tries}, "
                            f"jitter={sc.jitter}, which a scenario file cannot hold (the "
                            f"loader's are 200 and 0)")
    subs = []
    for g in sc.subgroups:
        sub: dict[str, Any] = {"behavior": g.behavior.value, "site": g.site.tolist()}
        if g.radius is not None:
            sub["radius"] = float(g.radius)
        if g.positions is not None:
            sub["positions"] = np.asarray(g.positions).tolist()
        else:
            sub["count"] = int(g.count)
            if g.start is not None:
                sub["start"] = np.asarray(g.start).tolist()
        subs.append(sub)
    return {"name": sc.name, "workspace": sc.workspace.tolist(), "dt": sc.limits.dt,
            "params": sc.limits.to_dict(),
            "obstacles": [{"vertices": p.tolist()} for p in sc.obstacles.polygons()],
            "subgroups": subs}


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not np.isfinite(v):
            raise ScenarioError(f"a scenario file cannot hold the number {v!r}")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise ScenarioError(f"a scenario file cannot hold {type(v).__name__} {v!r}")


def scenario_to_toml(sc: Scenario, header: str = "") -> str:
    """``sc`` as the text of a scenario file, ``header`` (any lines) as ``#`` comments on
    top."""
    d = scenario_to_dict(sc)
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    lines += [f"name = {_value(d['name'])}", f"workspace = {_value(d['workspace'])}",
              f"dt = {_value(d['dt'])}", "", "[params]"]
    lines += [f"{k} = {_value(v)}" for k, v in d["params"].items()]
    for ob in d["obstacles"]:
        lines += ["", "[[obstacles]]", f"vertices = {_value(ob['vertices'])}"]
    for sub in d["subgroups"]:
        lines += ["", "[[subgroups]]"] + [f"{k} = {_value(v)}" for k, v in sub.items()]
    return "\n".join(lines) + "\n"


def write_scenario(sc: Scenario, path: str | Path, header: str = "") -> Path:
    """Write ``sc`` as a scenario file at ``path`` (:func:`scenario_to_toml`); returns it."""
    path = Path(path)
    path.write_text(scenario_to_toml(sc, header), encoding="utf-8")
    return path
