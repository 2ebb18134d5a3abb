"""Ctrl-C while numba loads or compiles a kernel: never raise inside llvmlite's cache hooks.

LLVM calls llvmlite's object-cache hooks (ctypes callbacks) while numba compiles a kernel or
loads one from its on-disk cache. A signal handler that raises there (Python's own SIGINT
handler raises ``KeyboardInterrupt``) has its exception dropped by ctypes ("Exception ignored
in ..."), and the hook returns without the object code: the kernel is left with no code and
its first call segfaults. A user who presses Ctrl-C (or a notebook's interrupt) while the env's
kernels load would lose the process instead of getting a ``KeyboardInterrupt``.

So while numba holds its compiler lock (its ``"numba:compiler_lock"`` event, which brackets
every cache load and every compile) in the main thread, SIGINT's Python handler is wrapped:
a signal that lands inside one of those hooks, or inside a finaliser (a ``__del__``, where
Python drops the exception too, and llvmlite frees its objects in them all through a
compile), is held back: delivered again 10 ms later (:func:`redeliver_later`), out of the
hook by then, and at the latest when numba lets the lock go. Anywhere else the user's handler
runs at once, as before. The handler in place before the lock is put back when numba lets it
go. The CLI's own handler (``experiments.workers``) uses the same hook test.
"""

from __future__ import annotations

import _thread
import signal
import threading
from types import FrameType
from typing import Any

__all__ = ["guard_compiles", "in_cache_hook", "in_finaliser", "redeliver_later"]

#: llvmlite's object-cache hooks (``llvmlite/binding/executionengine.py``)
CACHE_HOOKS = frozenset({"_raw_object_cache_notify", "_raw_object_cache_getbuffer"})
RETRY_SECONDS = 0.01


def in_cache_hook(frame: FrameType | None) -> bool:
    """``frame`` or one of its callers is one of llvmlite's object-cache hooks."""
    while frame is not None:
        code = frame.f_code
        if code.co_name in CACHE_HOOKS and "llvmlite" in code.co_filename:
            return True
        frame = frame.f_back
    return False


def in_finaliser(frame: FrameType | None) -> bool:
    """``frame`` or one of its callers is a ``__del__`` (an exception raised there is
    printed as "Exception ignored" and dropped)."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def redeliver_later(signum: int, still=None) -> None:
    """Deliver ``signum`` to the main thread again in :data:`RETRY_SECONDS` (its Python
    handler runs then; nothing happens if it has none), unless ``still()`` (when given) says
    it was delivered meanwhile."""
    def again() -> None:
        if still is None or still():
            _thread.interrupt_main(signal.Signals(signum))

    retry = threading.Timer(RETRY_SECONDS, again)
    retry.daemon = True
    retry.start()


class _Guard:
    """The wrapped SIGINT handler while numba's compiler lock is held."""

    depth = 0  # nesting of the compiler lock in the main thread (it is reentrant)
    previous: Any = None  # the handler to call outside the hooks and to put back
    listener: Any = None
    held: int | None = None  # a signal held back, not delivered yet

    @classmethod
    def handler(cls, signum: int, frame: FrameType | None) -> Any:
        if in_cache_hook(frame) or in_finaliser(frame):
            cls.held = signum
            redeliver_later(signum, still=lambda: cls.held is not None)
            return None
        cls.held = None
        previous = cls.previous
        if callable(previous):
            return previous(signum, frame)
        return None

    @classmethod
    def enter(cls) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signals run in the main thread; only it can set their handlers
        cls.depth += 1
        if cls.depth > 1:
            return
        current = signal.getsignal(signal.SIGINT)
        # SIG_DFL / SIG_IGN / None (set outside Python): nothing raises in the hooks
        cls.previous = current if callable(current) else None
        if cls.previous is not None:
            signal.signal(signal.SIGINT, cls.handler)

    @classmethod
    def leave(cls) -> None:
        if threading.current_thread() is not threading.main_thread() or cls.depth == 0:
            return
        cls.depth -= 1
        if cls.depth > 0:
            return
        previous, cls.previous = cls.previous, None
        if previous is not None and signal.getsignal(signal.SIGINT) == cls.handler:
            signal.signal(signal.SIGINT, previous)
        held, cls.held = cls.held, None
        if held is not None and callable(previous):  # out of every hook now: deliver it
            previous(held, None)  # Python's own handler raises KeyboardInterrupt here


def guard_compiles() -> None:
    """Wrap SIGINT's handler while numba's compiler lock is held (idempotent; the kernels
    package calls it when it is imported, before any kernel loads)."""
    if _Guard.listener is not None:
        return
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            _Guard.enter()

        def on_end(self, ev: event.Event) -> None:
            _Guard.leave()

    _Guard.listener = _Listener()
    event.register("numba:compiler_lock", _Guard.listener)
