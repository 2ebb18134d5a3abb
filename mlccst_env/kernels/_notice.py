"""The one line a process logs before it first compiles a kernel of this package.

A cold numba cache makes the first filter call or env reset of a fresh install take tens of
seconds; without a word that looks like a hang. So the first time in a process that numba is
about to *compile* (not load from the on-disk cache) a dispatcher defined in
``mlccst_env.kernels``, this module logs one line on the ``mlccst_env.kernels`` logger at
WARNING: what is compiling, about how long it takes, and where it is cached::

    mlccst_env: compiling the numba kernels on first use (about 91 s in all on 2 cores); cached
    in <dir> for later runs (python -m mlccst_env.kernels compiles them all ahead)

WARNING, because a library should not print: without logging configured Python writes it to
stderr (the last-resort handler); an application that configures logging gets it through its
handlers; ``logging.getLogger("mlccst_env.kernels").setLevel(logging.ERROR)`` silences it,
and so does the environment variable ``MLCCST_ENV_COMPILE_NOTICE=0`` (also in subprocesses:
the test suite sets it, since its tests read their commands' stderr line by line).
It is logged once per process and never when every kernel loads from the cache: the hook is
numba's ``"numba:compile"`` event (``numba.core.event``), which numba broadcasts only after
the cache lookup missed. ``python -m mlccst_env.kernels`` shows its own progress instead
(:func:`quiet`).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from typing import Any

from numba.core import event

__all__ = ["install", "message", "quiet"]

LOGGER = logging.getLogger("mlccst_env.kernels")
_PACKAGE = __name__.rpartition(".")[0]  # "mlccst_env.kernels"
#: about how long compiling every kernel takes: the sum of the warm-up entries' seconds
#: (``warmup.ENTRIES``, CPU of one process on the 2-core development machine); a constant,
#: since importing the warm-up here would close an import cycle (tests/test_kernels_warmup.py
#: checks that the two agree: add a kernel's seconds here too)
COLD_SECONDS = 90.6
ENV_SWITCH = "MLCCST_ENV_COMPILE_NOTICE"  # "0": no line


class _State:
    logged = False  # once per process
    quiet = 0  # > 0 inside quiet()
    listener: Any = None


def is_ours(dispatcher: Any) -> bool:
    """Whether ``dispatcher`` (a numba dispatcher) is defined in this package."""
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", None) or ""
    return module == _PACKAGE or module.startswith(_PACKAGE + ".")


def cache_dir(dispatcher: Any = None) -> str:
    """The directory numba caches ``dispatcher`` (default: a kernel of this package) in."""
    if dispatcher is None:
        from .geometry import segments_occluded as dispatcher
    path = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)
    return str(path) if path else os.environ.get("NUMBA_CACHE_DIR", "numba's cache directory")


def estimate_seconds() -> float:
    """About how long compiling every kernel takes (:data:`COLD_SECONDS`)."""
    return COLD_SECONDS


def message(dispatcher: Any = None) -> str:
    """The line logged before the first cold compile."""
    return (f"mlccst_env: compiling the numba kernels on first use (about "
            f"{estimate_seconds():.0f} s in all on 2 cores); cached in {cache_dir(dispatcher)} "
            f"for later runs (python -m mlccst_env.kernels compiles them all ahead)")


def on_compile(dispatcher: Any) -> bool:
    """Log :func:`message` if ``dispatcher`` is ours and nothing was logged in this process
    yet (and not inside :func:`quiet`); return whether it logged."""
    if _State.logged or _State.quiet or not is_ours(dispatcher):
        return False
    if os.environ.get(ENV_SWITCH, "1").strip() == "0":
        return False
    _State.logged = True
    LOGGER.warning(message(dispatcher))
    return True


class _Listener(event.Listener):
    def on_start(self, ev: event.Event) -> None:
        data = ev.data if isinstance(ev.data, dict) else {}
        with contextlib.suppress(Exception):  # never break a compile over a log line
            on_compile(data.get("dispatcher"))

    def on_end(self, ev: event.Event) -> None:
        pass


def install() -> None:
    """Listen to numba's compile events (idempotent; called when the package is imported)."""
    if _State.listener is None:
        _State.listener = _Listener()
        event.register("numba:compile", _State.listener)


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """No line inside this block (the warm-up command prints its own progress)."""
    _State.quiet += 1
    try:
        yield
    finally:
        _State.quiet -= 1
