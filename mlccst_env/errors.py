"""The package's exception hierarchy.

Every error raised on bad user input derives from :class:`MLCCSTError`, so a caller can catch
one type. The concrete classes also derive from the matching built-in (``ValueError``,
``KeyError``, ``ImportError``) so generic handlers keep working.
"""

from __future__ import annotations


class MLCCSTError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(MLCCSTError, ValueError):
    """A parameter, option or configuration value is invalid (names the key and the value)."""


class ScenarioError(ConfigError):
    """A scenario (built-in or TOML file) is malformed or its start state is infeasible."""


class InputError(MLCCSTError, ValueError):
    """An array handed to a function has the wrong shape, dtype, or non-finite entries."""


class UnknownAgentError(MLCCSTError, KeyError):
    """An action dict names an agent the environment does not have."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class MissingDependencyError(MLCCSTError, ImportError):
    """An optional dependency is missing; the message carries the pip command to install it."""


def require(module: str, extra: str):
    """Import an optional dependency or raise :class:`MissingDependencyError` naming the extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise MissingDependencyError(
            f"{module!r} is needed for this feature: pip install 'mlccst_env[{extra}]'"
        ) from exc


def interrupt_of(exc: BaseException) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` (e.g. a signal handler's) that ``exc`` was raised from, if
    any. A handler that raises while C code runs Python on its behalf - numba's dispatcher
    boxing a kernel's result - reaches the caller as ``SystemError("... returned a result
    with an exception set")`` chained to it: every broad ``except Exception`` handler of the
    package re-raises that interrupt instead of recording a failure."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


def reason(exc: BaseException, limit: int = 200) -> str:
    """The first line of ``exc``'s message (its type's name when it has none), at most
    ``limit`` characters: what a one-line error quotes of a dependency's exception."""
    text = str(exc).strip()
    return text.splitlines()[0][:limit] if text else type(exc).__name__
