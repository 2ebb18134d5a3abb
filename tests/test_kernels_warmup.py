"""The kernels' warm-up list and the one line logged before a process's first cold compile.

No test here compiles the whole package: the warm-up list is checked against the package's
exports, the notice's logic on stand-in dispatchers, and one subprocess pair compiles two
tiny kernels into an empty cache (the line once), then loads them (no line).
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

from mlccst_env import kernels as K
from mlccst_env.kernels import _notice, warmup

ROOT = Path(__file__).resolve().parents[1]


def test_every_exported_kernel_has_a_warmup_entry():
    names = [e.name for e in warmup.ENTRIES]
    assert len(names) == len(set(names))
    covered = {id(e.kernel) for e in warmup.ENTRIES}
    exported = {name: getattr(K, name) for name in K.__all__}
    missing = [name for name, obj in exported.items()
               if isinstance(obj, CPUDispatcher) and id(obj) not in covered]
    assert missing == [], f"add a warmup.Entry for {missing}"
    assert all(isinstance(e.kernel, CPUDispatcher) and e.seconds > 0 for e in warmup.ENTRIES)
    # the first-use line quotes the entries' sum
    assert _notice.COLD_SECONDS == pytest.approx(sum(e.seconds for e in warmup.ENTRIES))


def test_every_entry_call_runs_with_the_packages_argument_types():
    """Each entry's call is what ``python -m mlccst_env.kernels`` runs in its workers (a bad
    call there fails the install step): all of them run on the fixture and leave their
    kernel compiled (or loaded). Whether a call adds a second specialisation is the warm-up
    command's own check (other tests here call kernels with other types on purpose)."""
    f = warmup.fixture()
    for e in warmup.ENTRIES:
        e.call(f)
        assert len(e.kernel.overloads) >= 1, e.name


def test_entry_names_and_schedule():
    assert warmup.entry_names("filter") == warmup.FILTER_KERNELS
    every = warmup.entry_names("all")
    assert every == tuple(e.name for e in warmup.ENTRIES) == warmup.entry_names("rollout")
    assert warmup.entry_names(["spanning_tree"]) == ("spanning_tree",)
    with pytest.raises(ValueError, match="no warm-up entry"):
        warmup.entry_names(["no_such_kernel"])
    tasks = warmup._schedule(every)
    assert sorted(n for t in tasks for n in t) == sorted(every)  # each entry once
    by_name = {e.name: e for e in warmup.ENTRIES}
    for task in tasks:  # one group per task, in list order
        assert len({by_name[n].group or n for n in task}) == 1
        assert list(task) == [n for n in every if n in task]
    cost = [sum(by_name[n].seconds for n in t) for t in tasks]
    assert cost == sorted(cost, reverse=True)  # longest first
    team = next(t for t in tasks if "team_step" in t)
    assert team[-1] == "team_step" and {"team_figures", "observations", "waypoints"} <= set(team)


def _fake_dispatcher(module: str):
    def fn():
        pass

    fn.__module__ = module
    return types.SimpleNamespace(py_func=fn)


def test_notice_once_per_process_for_this_package_only(monkeypatch, caplog):
    monkeypatch.setattr(_notice._State, "logged", False)
    caplog.set_level(logging.WARNING, logger="mlccst_env.kernels")
    monkeypatch.setenv(_notice.ENV_SWITCH, "0")  # the suite's setting (conftest): silent
    assert not _notice.on_compile(_fake_dispatcher("mlccst_env.kernels.team"))
    monkeypatch.setenv(_notice.ENV_SWITCH, "1")
    assert not _notice.on_compile(_fake_dispatcher("numpy.linalg"))  # not ours
    assert not _notice.on_compile(_fake_dispatcher("mlccst_env.kernels_other"))
    with _notice.quiet():
        assert not _notice.on_compile(_fake_dispatcher("mlccst_env.kernels.team"))
    assert caplog.records == []
    assert _notice.on_compile(_fake_dispatcher("mlccst_env.kernels.team"))
    assert not _notice.on_compile(_fake_dispatcher("mlccst_env.kernels.rows"))  # once
    assert len(caplog.records) == 1
    line = caplog.records[0].getMessage()
    assert line.startswith("mlccst_env: compiling the numba kernels on first use")
    total = sum(e.seconds for e in warmup.ENTRIES)
    assert f"about {total:.0f} s" in line and "python -m mlccst_env.kernels" in line
    assert "\n" not in line


def test_notice_names_the_kernels_cache_directory():
    path = K.segments_occluded._cache._cache_path
    assert _notice.cache_dir() == path
    assert path in _notice.message(K.segments_occluded)


def _first_calls(cache: Path) -> list[str]:
    code = ("import numpy as np\n"
            "from mlccst_env.kernels import clip_saturate, los_margins\n"
            "clip_saturate(np.zeros((3, 2)), 1.0, 0.2, 0.2)\n"
            "los_margins(np.ones(2), 0.5, 0.01, 1.0)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    env[_notice.ENV_SWITCH] = "1"  # the suite silences it (conftest)
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=600, check=True)
    return [line for line in out.stderr.splitlines() if line.startswith("mlccst_env:")]


def test_first_cold_compile_prints_one_line_and_a_cached_run_none(tmp_path):
    lines = _first_calls(tmp_path)  # two kernels compile: one line
    assert len(lines) == 1, lines
    assert "compiling the numba kernels on first use" in lines[0]
    assert str(tmp_path) in lines[0] and "cached in" in lines[0]
    assert _first_calls(tmp_path) == []  # both load from the cache: nothing
