"""Fault injection for the experiments layer: signals to sweeps, kill -9 into a used --out, a
full disk, crash-damaged and foreign sweep files, bad input, and the core install (no extras).

Process checks read ``/proc`` (no psutil): a worker counts as gone once it no longer exists or
is a zombie (dead, waiting for init to reap it).
"""

import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mlccst_env.cli import main
from mlccst_env.errors import ConfigError, MissingDependencyError
from mlccst_env.experiments import (
    CSV_COLUMNS,
    TRIAL_COLUMNS,
    OutputError,
    RolloutConfig,
    RunDirError,
    read_csv,
    records,
    run_compare,
    run_rollout,
    run_scale,
    verify_run,
)
from mlccst_env.experiments import scale as scale_mod
from mlccst_env.experiments.outputs import OutState, inspect_out
from mlccst_env.experiments.records import CsvAppender, write_csv, write_json

MLCCST = [sys.executable, "-m", "mlccst_env"]
ON_LINUX = sys.platform.startswith("linux")
needs_proc = pytest.mark.skipif(not ON_LINUX, reason="process checks read /proc")


def _stat(pid: int) -> list[str] | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _gone(pid: int) -> bool:
    st = _stat(pid)
    return st is None or st[0] in ("Z", "X")


def _children(pid: int) -> list[int]:
    kids = []
    for d in os.listdir("/proc"):
        if d.isdigit() and (st := _stat(int(d))) is not None and int(st[1]) == pid:
            kids.append(int(d))
    return kids


def _wait_for(cond, timeout: float, step: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step)
    return cond()


def _rows(path: Path) -> int:
    """Complete (newline-terminated) data lines of a CSV."""
    try:
        return max(path.read_bytes().count(b"\n") - 1, 0)
    except FileNotFoundError:
        return 0


def _fingerprint(d: Path) -> dict | None:
    if not d.is_dir():
        return None
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def _one_line(err: str, cmd: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"mlccst {cmd}:"), err
    return lines[0]


def _main(args, capsys) -> tuple[int, str, str]:
    try:
        rc = main(args)
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


# --- item 1: signals to a sweep -------------------------------------------------------------

# long enough that the sweep is still running when the signal lands (a trial takes ~0.1 s)
SWEEP = ["--sizes", "6", "8", "--trials", "4", "--methods", "mlccst", "mccst", "--steps", "600"]
SWEEP_KW = {"sizes": (6, 8), "trials": 4, "methods": ("mlccst", "mccst"), "steps": 600}
SWEEP_TRIALS = 16


@needs_proc
@pytest.mark.parametrize("backend, sig, group, resume", [
    ("process", signal.SIGINT, True, True),    # Ctrl-C in a terminal: the whole process group
    ("process", signal.SIGTERM, False, False),  # `kill PID` of the main process only
    ("process", signal.SIGKILL, False, True),  # kill -9 of the main process: workers follow
    ("serial", signal.SIGINT, True, False),
])
def test_signal_stops_sweep_keeps_rows_leaves_no_worker_and_resume_completes(
        tmp_path, backend, sig, group, resume):
    out = tmp_path / "s"
    with (tmp_path / "err").open("w") as err:
        p = subprocess.Popen([*MLCCST, "scale", *SWEEP, "--backend", backend, "--workers", "2",
                              "--out", str(out), "--quiet"], start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=err)
    try:
        assert _wait_for(lambda: _rows(out / "scale.csv") >= 1, 90), "no trial finished"
        workers = _children(p.pid)
        assert len(workers) == (2 if backend == "process" else 0)
        before = _rows(out / "scale.csv")
        t0 = time.monotonic()
        (os.killpg if group else os.kill)(p.pid, sig)
        p.wait(timeout=30)
        elapsed = time.monotonic() - t0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    # the requirement is about a second (measured 0.2-0.4 s, also with the cores saturated); the
    # bound is loose because a signal waits for a row's fsync, which a suite running other disk
    # tests in parallel can stretch to seconds
    assert elapsed < 10.0
    assert _wait_for(lambda: all(_gone(w) for w in workers), 5.0), "a worker outlived the sweep"
    kept = _rows(out / "scale.csv")
    assert 1 <= before <= kept < SWEEP_TRIALS  # nothing finished is lost; it did stop early
    stderr = (tmp_path / "err").read_text()
    if sig == signal.SIGKILL:
        assert p.returncode == -signal.SIGKILL
    else:
        assert p.returncode == 128 + sig, (p.returncode, stderr)
        line = _one_line(stderr, "scale")
        assert f"interrupted by {signal.Signals(sig).name}; {kept} trial(s) finished" in line
    rows = read_csv(out / "scale.csv")
    assert len(rows) == kept and len({(r["size"], r["seed"], r["method"]) for r in rows}) == kept
    if not resume:
        return
    res = run_scale(**SWEEP_KW, out_dir=out, backend="process", workers=2, progress=False,
                    figure=False)
    assert (res.skipped, res.ran, res.not_run) == (kept, SWEEP_TRIALS - kept, 0)
    rows = read_csv(out / "scale.csv")
    keys = [(r["size"], r["seed"], r["method"]) for r in rows]
    assert len(keys) == len(set(keys)) == SWEEP_TRIALS  # no duplicate, nothing missing
    assert {r["run_id"] for r in rows} == {res.run_id} and all(r["status"] == "ok" for r in rows)


@needs_proc
def test_thread_fallback_kills_a_worker_whose_parent_died(tmp_path):
    """Where prctl is not available a watcher thread ends the worker (here forced)."""
    script = (
        "import os, sys, time\n"
        "from mlccst_env.experiments.workers import die_with_parent\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    assert die_with_parent(os.getppid(), use_prctl=False, poll=0.05) == 'thread'\n"
        "    time.sleep(60)\n"
        "    os._exit(0)\n"
        "print(pid, flush=True)\n"
        "time.sleep(0.5)\n"
        "os._exit(0)\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=60)
    child = int(r.stdout.split()[0])
    try:
        assert _wait_for(lambda: _gone(child), 5.0), "the orphan kept running"
    finally:
        if not _gone(child):
            os.kill(child, signal.SIGKILL)


def test_a_signal_waits_for_the_critical_section_to_end():
    from mlccst_env.experiments.workers import Interrupted, deferred_signals, handle_signals

    done = []
    with pytest.raises(Interrupted) as info, handle_signals():
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler has run by now, and held the signal back
            done.append("row written and counted")
    assert done and info.value.signum == signal.SIGTERM
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with handle_signals():  # an ignored signal (nohup) stays ignored
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, old)


_run_trial = scale_mod.run_trial


def crash_on_mccst(spec):
    """A trial whose worker process dies (module level: the pool pickles it by name)."""
    if spec.method == "mccst":
        os._exit(3)
    return _run_trial(spec)


def test_a_dead_worker_loses_only_unfinished_trials(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(scale_mod, "run_trial", crash_on_mccst)
    kw = dict(sizes=(6,), trials=2, methods=("mlccst",), steps=4, out_dir=tmp_path / "s",
              workers=2, backend="process", progress=False, figure=False)
    assert run_scale(**kw).ran == 2  # healthy trials
    res = run_scale(**dict(kw, methods=("mlccst", "mccst")))
    assert res.not_run == 2 and res.ran == 0 and len(res.rows) == 2
    monkeypatch.undo()
    res = run_scale(**dict(kw, methods=("mlccst", "mccst")))
    assert (res.ran, res.skipped, res.not_run) == (2, 2, 0)
    assert len(read_csv(tmp_path / "s" / "scale.csv")) == 4


@needs_proc
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_rollout_removes_its_staging_dir(tmp_path, sig):
    out = tmp_path / "r"
    run_rollout(RolloutConfig(num_robots=6, steps=3, animation=False), out_dir=out,
                progress=False)
    before = _fingerprint(out)
    with (tmp_path / "err").open("w") as err:
        p = subprocess.Popen([*MLCCST, "rollout", "--num-robots", "12", "--steps", "100000",
                              "--no-animation", "--overwrite", "--out", str(out), "--quiet"],
                             start_new_session=True, stdout=subprocess.DEVNULL, stderr=err)
    try:
        assert _wait_for(lambda: any(tmp_path.glob(".r.mlccst-*.tmp")), 60)
        os.killpg(p.pid, sig)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 128 + sig
    line = _one_line((tmp_path / "err").read_text(), "rollout")
    assert line.startswith("mlccst rollout: interrupted")
    assert _fingerprint(out) == before and not list(tmp_path.glob(".r.*"))


FIRE_IN_HOOK = r'''
import os, signal, sys
calls = 0
def fire_in_hook(frame, event, arg):  # SIGINT inside the K-th of llvmlite's object-cache hooks
    global calls
    if event == "call" and frame.f_code.co_name.startswith("_raw_object_cache_"):
        calls += 1
        if calls == K:
            sys.setprofile(None)
            os.kill(os.getpid(), signal.SIGINT)
'''

IN_HOOK = FIRE_IN_HOOK + r'''
K = int(sys.argv[2])
from mlccst_env.cli import main
sys.setprofile(fire_in_hook)
code = main(["rollout", "--num-robots", "6", "--steps", "50", "--no-animation", "--quiet",
             "--out", sys.argv[1]])
print(calls, file=sys.stderr)
sys.exit(code)
'''


@pytest.mark.parametrize("k", [2, 6, 12])
def test_a_signal_while_a_kernel_loads_stops_the_run_without_a_crash(tmp_path, k):
    # LLVM calls llvmlite's object-cache hooks (ctypes callbacks) while numba compiles a kernel
    # or loads it from the cache. An Interrupted raised there was dropped and left the kernel
    # without code: its first call segfaulted (CI saw exit -11 on Ctrl-C).
    p = subprocess.run([sys.executable, "-c", IN_HOOK, str(tmp_path / "r"), str(k)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 128 + signal.SIGINT, p.stderr
    *lines, calls = p.stderr.strip().splitlines()
    assert int(calls) == k, p.stderr  # the signal came inside the k-th hook
    assert len(lines) == 1 and lines[0].startswith("mlccst rollout: interrupted"), p.stderr
    assert not (tmp_path / "r").exists() and not list(tmp_path.glob(".r.*"))


IN_HOOK_LIBRARY = FIRE_IN_HOOK + r"""
K = int(sys.argv[1])  # as IN_HOOK, with Python's own SIGINT handler
import numpy as np
def cell():  # what a notebook user runs, and runs again after the interrupt
    import mlccst_env
    from mlccst_env.wrappers import MLCCSTShield
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=6), method="mlccst")
    env.reset(seed=0)
    for _ in range(3):
        infos = env.step({a: np.zeros(2) for a in env.agents})[4]
    return len(infos)
sys.setprofile(fire_in_hook)
try:
    cell()
    print("not interrupted", calls)
except KeyboardInterrupt:
    print("KeyboardInterrupt", calls)
sys.setprofile(None)
assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
print("again", cell() == 6)
"""


@pytest.mark.parametrize("k", [3, 6, 12])
def test_ctrl_c_while_a_kernel_loads_is_a_keyboard_interrupt_outside_the_cli(k):
    # the library's users (a notebook's interrupt, Ctrl-C in a script) have Python's own
    # handler: its KeyboardInterrupt, raised in a cache hook, was dropped and the process
    # segfaulted (k = 3, 6, 12 from a warm cache). Now the user gets the KeyboardInterrupt,
    # SIGINT's handler is theirs again, and the same code runs afterwards.
    p = subprocess.run([sys.executable, "-c", IN_HOOK_LIBRARY, str(k)], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split() == ["KeyboardInterrupt", str(k), "again", "True"], \
        p.stdout + p.stderr[-3000:]
    assert "Exception ignored" not in p.stderr, p.stderr[-2000:]


def test_ctrl_c_during_the_daqp_bridge_self_test_interrupts_and_keeps_the_bridge(monkeypatch):
    # found by the test above: the interrupt came back through numba's dispatcher as a
    # SystemError, which the self-test's broad handler took for a broken daqp: the bridge was
    # turned off for the process (a RuntimeWarning) and the KeyboardInterrupt was lost
    import warnings

    from mlccst_env.kernels import daqp_bridge as B

    def interrupted(settings):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("daqp_solve returned a result with an exception set") from exc

    monkeypatch.setattr(B, "_READY", [])
    monkeypatch.setattr(B, "_self_test", interrupted)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "bridge is off" warning
        with pytest.raises(KeyboardInterrupt):
            B.bridge_ready()
    assert B._READY == []  # nothing decided: the next call tests again
    monkeypatch.undo()
    assert B.bridge_ready()


def test_the_compile_guard_wraps_sigint_only_while_numba_holds_its_lock():
    from mlccst_env import _llvm_hooks as H

    seen = []
    def mine(signum, frame):
        seen.append(signum)
    old = signal.signal(signal.SIGINT, mine)
    try:
        H._Guard.enter()
        H._Guard.enter()  # the lock is reentrant
        assert signal.getsignal(signal.SIGINT) == H._Guard.handler
        H._Guard.handler(signal.SIGINT, sys._getframe())  # outside a hook: the user's, at once
        assert seen == [signal.SIGINT]
        H._Guard.leave()
        assert signal.getsignal(signal.SIGINT) == H._Guard.handler
        H._Guard.leave()
        assert signal.getsignal(signal.SIGINT) is mine  # theirs again
        H._Guard.leave()  # unbalanced: no effect
        assert signal.getsignal(signal.SIGINT) is mine
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        H._Guard.enter()  # an ignored SIGINT stays ignored
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        H._Guard.leave()
    finally:
        signal.signal(signal.SIGINT, old)


def test_a_held_signal_is_delivered_when_numba_lets_the_lock_go(monkeypatch):
    # a signal in a hook (or a finaliser) is held; if the 10 ms retry has not delivered it
    # by the time the outermost lock is released, the release delivers it: it is never lost
    from mlccst_env import _llvm_hooks as H

    monkeypatch.setattr(H, "RETRY_SECONDS", 60.0)  # the retry comes too late here
    seen = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))
    try:
        H._Guard.enter()
        H._Guard.enter()
        ns: dict = {}
        exec(compile("def __del__(h):\n    return h()\n", "<t>", "exec"), ns)  # a finaliser
        ns["__del__"](lambda: H._Guard.handler(signal.SIGINT, sys._getframe(1)))  # held
        assert seen == [] and H._Guard.held == signal.SIGINT
        H._Guard.leave()
        assert seen == []  # still inside the outer lock
        H._Guard.leave()
        assert seen == [signal.SIGINT] and H._Guard.held is None
    finally:
        signal.signal(signal.SIGINT, old)


def test_in_cache_hook_reads_the_callers_of_a_frame():
    from mlccst_env import _llvm_hooks as H

    here = sys._getframe()
    assert not H.in_cache_hook(here) and not H.in_cache_hook(None)
    ns: dict = {}
    exec(compile("def _raw_object_cache_getbuffer(f):\n    return f()\n",
                 "/x/llvmlite/binding/executionengine.py", "exec"), ns)
    assert ns["_raw_object_cache_getbuffer"](lambda: H.in_cache_hook(sys._getframe()))


# --- item 2: atomic run directories --------------------------------------------------------

DRIVER = r'''
import hashlib, json, os, shutil, signal, sys
from pathlib import Path
from mlccst_env.experiments import RolloutConfig, outputs, run_rollout, verify_run

out, earlier = Path(sys.argv[1]), Path(sys.argv[2])
cfg = RolloutConfig(num_robots=12, steps=6, save_trajectory=True, animation=False)

def fingerprint(d):
    if not d.is_dir():
        return None
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}

def reset():  # the earlier run back at `out`, as the test made it
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(earlier, out)

run_rollout(cfg, out_dir=None, progress=False)  # load every kernel once, before the forks

for mode, portable in (("before", False), ("after", False), ("after", True)):
  reset()
  for k in range(1, 60):
    pid = os.fork()
    if pid == 0:  # the run, killed at its k-th rename (before or after it)
        calls = [0]
        def tick():
            calls[0] += 1
            if calls[0] == k:
                os.kill(os.getpid(), signal.SIGKILL)
        def hook(real):
            def f(*a, **kw):
                if mode == "before":
                    tick()
                r = real(*a, **kw)
                if mode == "after":
                    tick()
                return r
            return f
        os.replace, os.rename = hook(os.replace), hook(os.rename)
        outputs._exchange = (lambda a, b: False) if portable else hook(outputs._exchange)
        run_rollout(cfg, out_dir=out, progress=False, overwrite=True)
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    killed = os.WIFSIGNALED(status)
    if portable:
        outputs.recover(out)  # what the next run does first
    try:
        complete = verify_run(out)["run_id"]
    except Exception:
        complete = None
    print(json.dumps({"mode": mode, "portable": portable, "k": k, "killed": killed,
                      "fingerprint": fingerprint(out), "complete": complete,
                      "num_robots": json.loads((out / "summary.json").read_text())[
                          "num_robots"] if complete else None}), flush=True)
    if not killed:
        break
'''


def test_kill9_at_every_write_leaves_earlier_run_or_complete_new_one(tmp_path):
    """kill -9 right before / after each rename of an --overwrite rollout (exchange swap), and
    after each rename of the portable two-rename swap (then the next run's recovery)."""
    out = tmp_path / "runs" / "r"
    earlier = run_rollout(RolloutConfig(num_robots=8, steps=8, save_trajectory=True,
                                        snapshots=(1, 8), frame_width=96), out_dir=out,
                          progress=False)
    before = _fingerprint(out)
    import shutil

    shutil.copytree(out, tmp_path / "earlier")
    (tmp_path / "driver.py").write_text(DRIVER)
    r = subprocess.run([sys.executable, str(tmp_path / "driver.py"), str(out),
                        str(tmp_path / "earlier")], capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr
    steps = [json.loads(line) for line in r.stdout.splitlines()]
    for mode in (("before", False), ("after", False), ("after", True)):
        mine = [s for s in steps if (s["mode"], s["portable"]) == mode]
        assert len(mine) >= 5 and mine[-1]["killed"] is False, mode  # every rename was hit
        assert any(s["killed"] and s["fingerprint"] == before for s in mine), mode
        for s in mine:
            if s["fingerprint"] == before:
                assert s["complete"] == earlier.run_id  # the earlier run, untouched
            else:  # or exactly one complete new run (N = 12), no file of the earlier one
                # (verify_run: no GIF or snapshot left beside the new run's listed files)
                assert s["complete"] not in (None, earlier.run_id) and s["num_robots"] == 12, s
    run_rollout(RolloutConfig(num_robots=6, steps=3, animation=False), out_dir=out,
                progress=False, overwrite=True)
    assert sorted(p.name for p in out.parent.iterdir()) == ["r"]  # no staging dir left


def test_kill9_mid_rollout_cli_leaves_the_earlier_run(tmp_path):
    out = tmp_path / "r"
    run_rollout(RolloutConfig(num_robots=8, steps=10, save_trajectory=True, animation=False),
                out_dir=out, progress=False)
    before = _fingerprint(out)
    p = subprocess.Popen([*MLCCST, "rollout", "--num-robots", "12", "--steps", "100000",
                          "--save-trajectory", "--no-animation", "--overwrite", "--out",
                          str(out), "--quiet"], start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert _wait_for(lambda: any(tmp_path.glob(".r.mlccst-*.tmp")), 60)
        time.sleep(0.3)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    assert _fingerprint(out) == before
    run_rollout(RolloutConfig(num_robots=6, steps=3, animation=False), out_dir=out,
                progress=False, overwrite=True)
    assert not list(tmp_path.glob(".r.*"))  # the killed run's staging dir was cleared


def test_used_out_is_refused_without_overwrite(tmp_path, capsys):
    out = tmp_path / "r"
    cfg = RolloutConfig(num_robots=6, steps=4, animation=False)
    first = run_rollout(cfg, out_dir=out, progress=False)
    before = _fingerprint(out)
    with pytest.raises(RunDirError, match="holds a rollout run"):
        run_rollout(cfg, out_dir=out, progress=False)
    rc, _, err = _main(["rollout", "--num-robots", "6", "--steps", "4", "--out", str(out),
                        "--quiet"], capsys)
    assert rc == 1 and "--overwrite" in _one_line(err, "rollout")
    rc, _, err = _main(["scale", "--sizes", "6", "--trials", "1", "--steps", "4", "--out",
                        str(out), "--quiet"], capsys)
    assert rc == 1 and "holds a rollout run" in _one_line(err, "scale")
    assert _fingerprint(out) == before
    again = run_rollout(cfg, out_dir=out, progress=False, overwrite=True)
    assert verify_run(out)["run_id"] == again.run_id != first.run_id
    (tmp_path / "empty").mkdir()
    run_rollout(cfg, out_dir=tmp_path / "empty", progress=False)  # an empty folder is free


def test_foreign_folder_is_never_written_or_cleared(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    for overwrite in (False, True):
        with pytest.raises(RunDirError, match="not an mlccst run"):
            run_rollout(RolloutConfig(num_robots=6, steps=3, animation=False), out_dir=out,
                        progress=False, overwrite=overwrite)
    rc, _, err = _main(["scale", "--sizes", "6", "--trials", "1", "--steps", "3", "--out",
                        str(out), "--overwrite", "--quiet"], capsys)
    assert rc == 1 and "not an mlccst run" in _one_line(err, "scale")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(RunDirError, match="is a file"):
        run_rollout(RolloutConfig(num_robots=6, steps=3), out_dir=tmp_path / "file",
                    progress=False)


def test_a_folder_of_runs_is_not_a_run_and_overwrite_never_clears_it(tmp_path, capsys):
    # a user's models/ (two runs and their notes) once read as a compare run: --overwrite
    # replaced the whole folder and deleted both runs and the notes
    models = tmp_path / "models"
    for name, marker in (("ppo_a", "train_summary.json"), ("ppo_b", "summary.json")):
        (models / name).mkdir(parents=True)
        (models / name / marker).write_text("{}")
    (models / "NOTES.md").write_text("keep me")
    before = _fingerprint(models)
    assert inspect_out(models).state == "foreign"
    rc, _, err = _main(["rollout", "--num-robots", "6", "--steps", "3", "--no-animation",
                        "--out", str(models), "--overwrite", "--quiet"], capsys)
    assert rc == 1 and "not an mlccst run" in _one_line(err, "rollout")
    assert _fingerprint(models) == before
    (models / "NOTES.md").unlink()  # method folders only: still a user's folder of runs
    assert inspect_out(models).state == "foreign"
    # a compare run without its compare.json (a crash, an older version) is still a run
    old = tmp_path / "old_compare"
    for method in ("mlccst", "mccst"):
        (old / method).mkdir(parents=True)
        (old / method / "metrics.csv").write_text("step\n")
    (old / "compare.png").write_bytes(b"png")
    assert inspect_out(old) == OutState("run", "compare")
    (old / "mine.txt").write_text("x")
    assert inspect_out(old).state == "foreign"


def test_an_empty_out_is_refused_not_read_as_the_working_directory(tmp_path, capsys,
                                                                    monkeypatch):
    (tmp_path / "r1").mkdir()
    (tmp_path / "r1" / "summary.json").write_text("{}")
    (tmp_path / "my_script.py").write_text("print(1)")
    monkeypatch.chdir(tmp_path)
    before = _fingerprint(tmp_path)
    rc, _, err = _main(["rollout", "--num-robots", "6", "--steps", "3", "--no-animation",
                        "--out", "", "--overwrite", "--quiet"], capsys)
    assert rc == 1 and "empty path" in _one_line(err, "rollout")
    assert _fingerprint(tmp_path) == before


def test_overwrite_through_a_symlinked_out_replaces_the_real_folder(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    cfg = RolloutConfig(num_robots=6, steps=3, animation=False)
    run_rollout(cfg, out_dir=tmp_path / "link", progress=False)
    res = run_rollout(cfg, out_dir=tmp_path / "link", progress=False, overwrite=True)
    assert (tmp_path / "link").is_symlink()
    assert verify_run(tmp_path / "real")["run_id"] == res.run_id
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


def test_compare_overwrite_leaves_no_stale_method_folder(tmp_path):
    cfg = RolloutConfig(num_robots=6, steps=4, frame_width=160, frame_stride=2)
    first = run_compare(cfg, ["mlccst", "mccst"], out_dir=tmp_path / "c", progress=False)
    assert {r.run_id for r in first.results.values()} == {first.run_id}
    res = run_compare(cfg.replace(animation=False), ["none"], out_dir=tmp_path / "c",
                      progress=False, overwrite=True)
    assert sorted(p.name for p in (tmp_path / "c").iterdir() if p.is_dir()) == ["none"]
    man = verify_run(tmp_path / "c")
    assert man["run_id"] == res.run_id and man["kind"] == "compare"
    assert json.loads((tmp_path / "c" / "compare.json").read_text())["run_id"] == res.run_id
    summary = json.loads((tmp_path / "c" / "none" / "summary.json").read_text())
    assert summary["run_id"] == res.run_id
    assert res.results["none"].paths["metrics"] == tmp_path / "c" / "none" / "metrics.csv"


@pytest.mark.skipif(sys.platform == "win32", reason="RLIMIT_FSIZE is POSIX")
def test_full_disk_error_names_the_file_and_keeps_the_earlier_run(tmp_path):
    import resource

    out = tmp_path / "r"
    run_rollout(RolloutConfig(num_robots=6, steps=5, animation=False), out_dir=out,
                progress=False)
    before = _fingerprint(out)

    def small_disk():  # writes past 20 kB fail with EFBIG, like a full disk
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    r = subprocess.run([*MLCCST, "rollout", "--num-robots", "12", "--steps", "200",
                        "--save-trajectory", "--no-animation", "--overwrite", "--out",
                        str(out), "--quiet"], preexec_fn=small_disk, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 1
    line = _one_line(r.stderr, "rollout")
    assert f"cannot write {out / 'metrics.csv'}: File too large" in line  # the final name
    assert _fingerprint(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_disk_error_while_appending_names_scale_csv(tmp_path, monkeypatch):
    real = records.os.write

    def full(fd, data):
        if b"mlccst" in data:  # the trial rows, not the header
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data)

    monkeypatch.setattr(records.os, "write", full)
    with pytest.raises(OutputError, match=r"cannot write .*scale\.csv: No space left"):
        run_scale(sizes=(6,), trials=1, methods=("mlccst",), steps=3, out_dir=tmp_path / "s",
                  backend="serial", progress=False, figure=False)


# --- item 2: append-only scale.csv, crash damage, foreign files ----------------------------

GRID = {"sizes": (6,), "trials": 2, "methods": ("mlccst", "mccst"), "steps": 4,
        "backend": "serial", "progress": False, "figure": False}


def test_resume_appends_after_a_cut_line_and_never_rewrites(tmp_path, capsys):
    out = tmp_path / "s"
    first = run_scale(**GRID, out_dir=out)
    csv = out / "scale.csv"
    data = csv.read_bytes()
    cut = data[: data.rindex(b"\n", 0, len(data) - 1) + 40]  # the last row cut by a kill
    csv.write_bytes(cut)
    res = run_scale(**GRID, out_dir=out)
    assert (res.ran, res.skipped, res.ignored) == (1, 3, 1)
    new = csv.read_bytes()
    assert new.startswith(cut + b"\n")  # appended after the fragment, nothing rewritten
    rows = read_csv(csv)
    assert len(rows) == 4 and {r["run_id"] for r in rows} == {first.run_id}
    # damage in the middle (NUL bytes, garbage): dropped and counted, the rest resumes
    csv.write_bytes(new + b"\0\0\0\0\n6,1,mlccst,ok,garbage\n")
    rc, out_text, err = _main(["scale", "--sizes", "6", "--trials", "2", "--methods", "mlccst",
                               "mccst", "--steps", "4", "--backend", "serial", "--out",
                               str(out), "--quiet"], capsys)
    assert rc == 0 and "0 trials run, 4 already" in out_text
    assert "3 line(s)" in _one_line(err, "scale")  # the fragment, the NULs, the garbage


@pytest.mark.parametrize("damage, words", [
    (lambda out: (out / "scale.json").write_text("{not json"), "scale.json"),
    (lambda out: (out / "scale.json").write_text("[1, 2]"), "not a sweep file"),
    (lambda out: (out / "scale.json").write_bytes(b"\xff\xfe\x00"), "scale.json"),
    (lambda out: (out / "scale.json").unlink(), "does not exist"),
    (lambda out: (out / "scale.csv").write_text("a,b,c\n1,2,3\n"), "foreign header"),
])
def test_damaged_or_foreign_sweep_files_give_one_line(tmp_path, capsys, damage, words):
    out = tmp_path / "s"
    run_scale(**GRID, out_dir=out)
    damage(out)
    before = _fingerprint(out)
    rc, _, err = _main(["scale", "--sizes", "6", "--trials", "2", "--methods", "mlccst",
                        "mccst", "--steps", "4", "--backend", "serial", "--out", str(out),
                        "--quiet"], capsys)
    assert rc == 1 and words in _one_line(err, "scale")
    assert "--overwrite" in err
    assert _fingerprint(out) == before  # nothing appended to a foreign file
    assert run_scale(**GRID, out_dir=out, overwrite=True).ran == 4


def test_two_sweeps_cannot_append_to_one_file(tmp_path):
    with CsvAppender(tmp_path / "x.csv", CSV_COLUMNS), pytest.raises(ConfigError,
                                                                     match="in use"):
        CsvAppender(tmp_path / "x.csv", CSV_COLUMNS)


def test_legacy_sweep_resumes_in_its_own_format(tmp_path):
    """A sweep of the previous version: no run ids, csv.DictWriter's CRLF line ends."""
    import csv

    out = tmp_path / "s"
    row = scale_mod.run_trial(scale_mod.TrialSpec(6, 0, "mlccst", steps=4))
    out.mkdir()
    write_json(out / "scale.json", {"settings": {"scenario": "paper", "steps": 4,
                                                 "dynamics": "single_integrator",
                                                 "params": {}}})
    with (out / "scale.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TRIAL_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerow(row)
    old = (out / "scale.csv").read_bytes()
    res = run_scale(**GRID, out_dir=out)
    assert (res.ran, res.skipped) == (3, 1)
    assert (out / "scale.csv").read_bytes().startswith(old)
    rows = read_csv(out / "scale.csv")
    assert list(rows[0]) == list(TRIAL_COLUMNS) and len(rows) == 4


# --- item 4: the solver, and fixing a sweep's stored settings ------------------------------

def test_bad_solver_is_refused_before_anything_is_written(tmp_path, capsys):
    rc, _, err = _main(["scale", "--sizes", "6", "--trials", "1", "--steps", "3", "--solver",
                        "nosuch", "--out", str(tmp_path / "s"), "--quiet"], capsys)
    assert rc == 1 and "'nosuch' is not installed" in _one_line(err, "scale")
    assert not (tmp_path / "s").exists()


def test_sweep_with_only_failed_trials_takes_corrected_settings(tmp_path, capsys):
    """What an older version left for `--solver nosuch`: the stored bad solver, all failed."""
    out = tmp_path / "s"
    out.mkdir()
    write_json(out / "scale.json", {"settings": {"scenario": "paper", "steps": 4,
                                                 "dynamics": "single_integrator",
                                                 "params": {"solver": "nosuch"}}})
    failed = [{"size": 6, "seed": 0, "method": m, "status": "failed", "steps": 4,
               "error": "ConfigError: QP solver 'nosuch' is not installed"}
              for m in ("mlccst", "mccst")]
    write_csv(out / "scale.csv", failed, TRIAL_COLUMNS)
    args = ["scale", "--sizes", "6", "--trials", "1", "--methods", "mlccst", "mccst",
            "--steps", "4", "--backend", "serial", "--out", str(out), "--quiet"]
    rc, text, err = _main(args, capsys)
    assert rc == 0 and "2 trials run, 0 already" in text
    assert "other settings and no ok trial; replaced it" in _one_line(err, "scale")
    assert json.loads((out / "scale.json").read_text())["settings"]["params"] == {}
    assert [r["status"] for r in read_csv(out / "scale.csv")] == ["ok", "ok"]
    # with an ok row the stored settings are kept: other settings are refused
    rc, _, err = _main([*args, "--param", "r_comm=0.6"], capsys)
    assert rc == 1 and "2 ok trial(s)" in _one_line(err, "scale")


def test_every_trial_failed_exits_nonzero(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(scale_mod, "run_trial", lambda s: {
        "size": s.size, "seed": s.seed, "method": s.method, "status": "failed",
        "error": "RuntimeError: boom"})
    rc, _, err = _main(["scale", "--sizes", "6", "--trials", "1", "--methods", "mlccst",
                        "--steps", "3", "--backend", "serial", "--out", str(tmp_path / "s"),
                        "--quiet"], capsys)
    assert rc == 1 and "every trial failed (first: RuntimeError: boom)" in _one_line(err,
                                                                                      "scale")


# --- item 5: bad input gives one line --------------------------------------------------------

@pytest.mark.parametrize("content, words", [
    ("[1, 2, 3]", "must hold a JSON object"),
    ('{"config": [1]}', "must hold a JSON object"),
    ('{"config": {"seed": -1}}', "seed must be an integer >= 0"),
    ('{"params": [1]}', "params must be a dict"),
    ('{"snapshots": "1,2"}', "snapshots must be a list"),
    ("{oops", "not readable JSON"),
])
def test_bad_config_file_gives_one_line(tmp_path, capsys, content, words):
    (tmp_path / "c.json").write_text(content)
    rc, _, err = _main(["rollout", "--config", str(tmp_path / "c.json"), "--out",
                        str(tmp_path / "o"), "--quiet"], capsys)
    assert rc == 1 and words in _one_line(err, "rollout")
    assert not (tmp_path / "o").exists()


# --- item 7: the core install (no viz extra) -------------------------------------------------

@pytest.fixture
def no_viz(monkeypatch):
    """`import matplotlib` / `import imageio` fail, as on a core-only install."""
    for mod in ("matplotlib", "matplotlib.pyplot", "imageio", "imageio.v3"):
        monkeypatch.setitem(sys.modules, mod, None)


def test_core_install_rollout_compare_scale_skip_figures_with_one_line(tmp_path, capsys,
                                                                       no_viz):
    viz = "needs the 'viz' extra (pip install 'mlccst_env[viz]')"
    rc, _, err = _main(["rollout", "--num-robots", "6", "--steps", "4", "--save-trajectory",
                        "--out", str(tmp_path / "r"), "--quiet"], capsys)
    assert rc == 0 and _one_line(err, "rollout") == f"mlccst rollout: skipped rollout.gif: {viz}"
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["skipped"] == ["rollout.gif"]
    assert set(verify_run(tmp_path / "r")["files"]) == {"metrics.csv", "summary.json",
                                                        "trajectory.npz"}
    rc, _, err = _main(["compare", "--num-robots", "6", "--steps", "4", "--methods", "mlccst",
                        "none", "--out", str(tmp_path / "c"), "--quiet"], capsys)
    assert rc == 0
    assert _one_line(err, "compare") == f"mlccst compare: skipped rollout.gif, compare.png: {viz}"
    assert (tmp_path / "c" / "compare.md").is_file() and (tmp_path / "c" / "none").is_dir()
    rc, _, err = _main(["scale", "--sizes", "6", "--trials", "1", "--methods", "mlccst",
                        "--steps", "4", "--backend", "serial", "--out", str(tmp_path / "s"),
                        "--quiet"], capsys)
    assert rc == 0 and _one_line(err, "scale") == f"mlccst scale: skipped scale.png: {viz}"
    assert (tmp_path / "s" / "scale.md").is_file()


@pytest.mark.parametrize("cmd", ["rollout", "compare"])
def test_core_install_explicit_snapshots_still_error(tmp_path, capsys, no_viz, cmd):
    rc, _, err = _main([cmd, "--num-robots", "6", "--steps", "4", "--snapshots", "1,4",
                        "--out", str(tmp_path / "o"), "--quiet"], capsys)
    assert rc == 1 and "pip install 'mlccst_env[viz]'" in _one_line(err, cmd)
    assert not (tmp_path / "o").exists()
    with pytest.raises(MissingDependencyError):
        run_rollout(RolloutConfig(num_robots=6, steps=4, snapshots=(1,)), out_dir=tmp_path / "o",
                    progress=False)



# --- a signal that surfaces through C code ----------------------------------------------------

def _through_c(signum=signal.SIGINT):
    """What numba's dispatcher does with a signal handler's exception raised while it boxes
    a kernel's result: SystemError chained to it."""
    from mlccst_env.experiments.workers import Interrupted

    try:
        raise Interrupted(signum)
    except Interrupted as exc:
        raise SystemError("CPUDispatcher(...) returned a result with an exception set") from exc


def test_interrupt_chained_in_a_system_error_stops_the_trial_not_records_it(monkeypatch):
    from mlccst_env.errors import interrupt_of
    from mlccst_env.experiments import rollout as rollout_mod
    from mlccst_env.experiments.workers import Interrupted

    try:
        _through_c()
    except SystemError as exc:
        assert isinstance(interrupt_of(exc), Interrupted)
    assert interrupt_of(ValueError("plain")) is None
    monkeypatch.setattr(rollout_mod, "run_rollout", lambda *a, **k: _through_c())
    spec = scale_mod.make_specs([6], 1, ["mlccst"], steps=5)[0]
    with pytest.raises(Interrupted):
        scale_mod.run_trial(spec)
    monkeypatch.setattr(rollout_mod, "run_rollout", lambda *a, **k: 1 / 0)
    assert scale_mod.run_trial(spec)["status"] == "failed"  # a real failure is still data


def test_interrupt_chained_in_a_system_error_is_not_a_solver_failure(monkeypatch):
    import numpy as np

    from mlccst_env.shield.qp import backends

    monkeypatch.setattr(backends, "_backend", lambda *a: _through_c())
    with pytest.raises(KeyboardInterrupt):
        backends.solve_qp(np.eye(2), np.zeros(2), None, None, None, None, "daqp")


def test_cli_exits_128_plus_signal_for_an_interrupt_through_c(monkeypatch, capsys):
    import mlccst_env.experiments as exp

    monkeypatch.setattr(exp, "run_rollout", lambda *a, **k: _through_c(signal.SIGTERM))
    assert main(["rollout", "--num-robots", "6", "--steps", "2", "--quiet"]) == 128 + 15
    assert "interrupted by SIGTERM" in capsys.readouterr().err


class _SignalInFinaliser:
    """Python runs a signal handler at the next bytecode, here inside ``__del__``, where the
    interpreter prints "Exception ignored" and drops the handler's exception (seen with
    llvmlite's finalisers during a rollout: the run went on as if no signal came)."""

    def __del__(self):
        signal.raise_signal(signal.SIGINT)


@needs_proc
@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
def test_a_signal_lost_in_a_finaliser_still_stops_the_rollout_and_the_sweep(capsys):
    from mlccst_env.experiments.workers import Interrupted, check_signals, handle_signals

    cfg = RolloutConfig(num_robots=6, steps=50, animation=False)
    for run in (lambda: run_rollout(cfg, out_dir=None, progress=False),
                lambda: run_scale(sizes=(6,), trials=1, methods=("mlccst",), steps=5,
                                  backend="serial", progress=False, figure=False)):
        with handle_signals():
            obj = _SignalInFinaliser()
            del obj  # the handler raised Interrupted inside __del__: dropped
            with pytest.raises(Interrupted) as err:
                run()
        assert err.value.signum == signal.SIGINT
    assert "Exception ignored" not in capsys.readouterr().err  # no traceback for the user
    check_signals()  # outside handle_signals the flag is gone: nothing raised
    run_rollout(cfg, out_dir=None, progress=False)


# --- item 3: a faulty solver inside a shielded rollout ---------------------------------------

@pytest.mark.parametrize("fault", ["none", "bare-none", "short", "nan", "raise", "bare-array"])
def test_faulty_solver_inside_env_step_falls_back_and_stays_safe(monkeypatch, fault):
    """Every other solver call answers badly (None, a bare None, a short or NaN solution, an
    exception, a bare array of the right length); env.step never raises, each bad answer that
    was needed becomes a counted fallback, and the team stays collision-free and connected."""
    import numpy as np

    import mlccst_env
    from mlccst_env.agents import TaskPolicy
    from mlccst_env.shield.qp import backends
    from mlccst_env.shield.qp.results import QPSolution
    from mlccst_env.wrappers import MLCCSTShield

    calls = {"n": 0}
    real_backend, real_raw = backends._backend, backends._daqp_raw

    def bad(n, good):
        calls["n"] += 1
        if calls["n"] % 2:
            return good()
        if fault == "none":
            return QPSolution(None, "failed", "no result")
        if fault == "bare-none":
            return None
        if fault == "raise":
            raise RuntimeError("solver crashed")
        x = np.full(n - 1 if fault == "short" else n, np.nan if fault == "nan" else 0.0)
        return x if fault == "bare-array" else QPSolution(x, "solved")

    monkeypatch.setattr(backends, "_backend", lambda P, q, *a: bad(
        len(q), lambda: real_backend(P, q, *a)))
    monkeypatch.setattr(backends, "_daqp_raw", lambda H, q, *a: bad(
        len(q), lambda: real_raw(H, q, *a)))
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=120))
    # the faults are the Python backends': the compiled fast path calls daqp's C function and
    # hands every QP it does not solve to this path (tests/test_fused_filter.py)
    env.filter.fast_path = None
    env.reset(seed=1)
    base = env.unwrapped
    policy = TaskPolicy(base.scenario, base.obs_layout)
    statuses = []
    while env.agents:
        _, _, _, _, infos = env.step(base.velocity_to_action(policy.team_action(base.world)))
        statuses.append(env.last_report.status)
        c = base.world.connectivity()
        assert c.connected and all(c.subgroup_connected)
        assert c.min_robot_distance >= base.limits.r_safe - 1e-9
        assert c.min_obstacle_distance >= base.limits.r_obs - 1e-9
    assert calls["n"] > 10  # the solver was needed
    fallbacks = sum(s in ("relaxed", "zero") for s in statuses)
    assert env.stats.fallbacks == fallbacks
    if fault == "bare-array":  # a right-length answer is used as a solution: no fallback
        assert fallbacks == 0 and env.stats.solver_failures == 0
    else:
        assert fallbacks > 0 and "zero" in statuses
        # counted as the solver's failures, not as infeasible problems
        assert env.stats.solver_failures >= fallbacks
        assert "infeasible" not in env.last_report.message or fault == "none"
    assert infos["robot_0"]["shield_solver_failures"] == env.last_report.solver_failures
