"""Interrupts and worker processes of the sweeps: prompt stop, no orphans, no lost rows.

- :func:`handle_signals` turns SIGINT, SIGTERM and SIGHUP into :class:`Interrupted` (a
  ``KeyboardInterrupt``) in the main thread, so every backend and the output staging clean up
  the same way whichever signal stopped the run; :func:`deferred_signals` holds a signal back
  until a critical section (logging one finished row, the cleanup) is done.
- :func:`run_pool` runs trials in a ``ProcessPoolExecutor`` whose workers ignore SIGINT (the
  parent decides) and die with their parent (:func:`die_with_parent`: ``prctl(PR_SET_PDEATHSIG,
  SIGKILL)`` on Linux, else a thread polling the parent). On an interrupt it cancels the
  queued trials, terminates the workers at once instead of waiting for running trials, hands
  every trial that did finish to ``finish`` and re-raises: the exit comes within about a second
  and only the trials that were running are lost.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager, suppress

from .._llvm_hooks import in_cache_hook, redeliver_later

__all__ = ["Interrupted", "check_signals", "deferred_signals", "die_with_parent", "handle_signals",
           "pid_alive", "run_pool"]

_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))
_deferring = 0  # depth of deferred_signals() blocks (main thread only)
_pending: int | None = None
_fired: int | None = None  # the last signal handled inside handle_signals() (main thread only)
_handling = 0  # depth of handle_signals() blocks
_PR_SET_PDEATHSIG = 1


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal (SIGINT, SIGTERM, SIGHUP); ``signum`` says which.

    A ``KeyboardInterrupt``, so ``except Exception`` (a trial's failure handler) never swallows
    it. The CLI exits with ``128 + signum``.
    """

    def __init__(self, signum: int = signal.SIGINT, message: str = ""):
        super().__init__(message or f"interrupted by {signal.Signals(signum).name}")
        self.signum = int(signum)


def _raise(signum, frame):
    global _pending, _fired
    _fired = signum
    if _deferring:
        _pending = signum
        return
    if in_cache_hook(frame):  # raising there would crash a kernel (``_llvm_hooks``)
        redeliver_later(signum)
        return
    raise Interrupted(signum)


def check_signals() -> None:
    """Raise :class:`Interrupted` if a signal was handled but its exception got lost.

    Python runs a signal handler at the next bytecode of the main thread, wherever that is; when
    it is a finaliser (``__del__`` of an object the garbage collector frees) the interpreter
    drops the ``Interrupted`` (and :func:`handle_signals` keeps it from printing "Exception
    ignored"). In llvmlite's object-cache hooks, which LLVM calls while numba compiles or loads
    a kernel, the handler does not raise at all (a dropped exception there leaves the kernel
    without code, and its first call segfaults): it delivers the signal again 10 ms later.
    Long loops (a rollout's steps, a sweep's trials) call this once per iteration, so such a
    signal still stops the run at the next step. A no-op outside
    :func:`handle_signals` and when no signal came."""
    if _fired is not None and not _deferring:
        raise Interrupted(_fired)


@contextmanager
def deferred_signals() -> Iterator[None]:
    """A signal handled by :func:`handle_signals` that arrives inside the block is raised
    when the block ends, so the block (e.g. writing a row and counting it) runs whole."""
    global _deferring, _pending
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1
        if not _deferring and _pending is not None:
            signum, _pending = _pending, None
            raise Interrupted(signum)


@contextmanager
def handle_signals() -> Iterator[None]:
    """Within the block, SIGINT / SIGTERM / SIGHUP raise :class:`Interrupted` in the main
    thread (a no-op in other threads, where handlers cannot be installed). A signal that is
    ignored (``nohup``, a background job) stays ignored. Old handlers are restored."""
    global _handling, _fired
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise) for s in (signal.SIGINT, *_SIGNALS)
           if signal.getsignal(s) is not signal.SIG_IGN}
    old_hook = sys.unraisablehook

    def quiet(unraisable) -> None:  # our Interrupted dropped in a finaliser: check_signals
        if not isinstance(unraisable.exc_value, Interrupted):  # raises it; no traceback
            old_hook(unraisable)

    sys.unraisablehook = quiet
    _handling += 1
    try:
        yield
    finally:
        _handling -= 1
        if not _handling:
            _fired = None
        sys.unraisablehook = old_hook
        for s, h in old.items():
            signal.signal(s, h)


def pid_alive(pid: int) -> bool:
    """Process ``pid`` exists (one we may not signal counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def die_with_parent(parent_pid: int, use_prctl: bool = True, poll: float = 0.25) -> str:
    """Make this process exit when ``parent_pid`` dies; returns the mechanism used.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (the kernel kills us with the parent).
    Elsewhere, or with ``use_prctl=False``: a daemon thread that ``os._exit``\\ s within
    ``poll`` seconds once we are re-parented or ``parent_pid`` is gone. Either way a parent
    that died before the call is noticed at once.
    """
    ppid = os.getppid()
    how = "thread"
    if use_prctl and sys.platform.startswith("linux"):
        with suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
                how = "prctl"
    if not pid_alive(parent_pid) or (ppid == 1 and parent_pid != 1):
        os._exit(1)
    if how == "thread":
        def watch():
            while os.getppid() == ppid and pid_alive(parent_pid):
                time.sleep(poll)
            os._exit(1)

        threading.Thread(target=watch, name="mlccst-parent-watch", daemon=True).start()
    return how


def _worker_init(parent_pid: int) -> None:
    """Pool worker start-up: the parent handles Ctrl-C; die with the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for s in _SIGNALS:
        signal.signal(s, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, *_SIGNALS})
    die_with_parent(parent_pid)


@contextmanager
def _signals_blocked() -> Iterator[None]:
    """Block SIGINT/SIGTERM while workers are forked, so none dies of Ctrl-C before its
    initializer ignores it (a pending signal reaches the parent when the block ends)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, *_SIGNALS})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _stop(pool: ProcessPoolExecutor, procs: list) -> None:
    """Cancel what is queued, terminate the workers now, reap them (no zombies), and let the
    pool's manager thread collect results already sent (at most a second)."""
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + 2.0
    for p in procs:
        with suppress(Exception):
            p.join(max(deadline - time.monotonic(), 0.05))
            if p.is_alive():
                p.kill()
                p.join(1.0)
    if manager is not None:
        manager.join(1.0)  # it reads what is left in the result pipe, then sees the pool broken


def run_pool(specs: Sequence, trial: Callable, finish: Callable[[dict], None],
             workers: int) -> int:
    """Run ``trial(spec)`` in ``workers`` processes, ``finish(row)`` as each ends (any order).

    :returns: the number of specs that did not run because a worker process died (the pool
        broke); ``0`` normally.
    :raises KeyboardInterrupt: (or :class:`Interrupted`) after stopping the workers and
        finishing every completed trial (module docstring).
    """
    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(specs))),
                               initializer=_worker_init, initargs=(os.getpid(),))
    futures: dict[Future, object] = {}
    handled: set[Future] = set()

    def harvest(done, strict: bool = True) -> None:
        for fut in done:
            if fut in handled or fut.cancelled() or isinstance(fut.exception(),
                                                                 BrokenProcessPool):
                continue
            handled.add(fut)
            if strict:
                finish(fut.result())  # a trial that raised (not run_trial's way) propagates
            elif fut.exception() is None:
                finish(fut.result())

    try:
        with _signals_blocked():
            for s in specs:
                futures[pool.submit(trial, s)] = s
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            check_signals()
            broken = [f for f in done if isinstance(f.exception(), BrokenProcessPool)]
            harvest(done)
            if broken:
                raise BrokenProcessPool(str(broken[0].exception()))
    except BrokenProcessPool:
        harvest([f for f in futures if f.done()])
        _stop(pool, list((pool._processes or {}).values()))
        return len(specs) - len(handled)
    except BaseException:
        with deferred_signals():  # a second Ctrl-C must not cut the cleanup short
            _stop(pool, list((pool._processes or {}).values()))
            harvest([f for f in futures if f.done()], strict=False)
        raise
    pool.shutdown(wait=True)
    return 0
