"""Small validators shared by every configuration object (world limits, filter knobs, run
configs): each returns the checked value or raises :class:`~mlccst_env.errors.ConfigError`
naming the owner, the field and the value it got.

Types are strict where a loose reading would hide a mistake: a bool is not an integer
(``count = true`` is refused), a string is not a bool (``prune = "no"`` is refused), and
numbers must be finite.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from .errors import ConfigError

__all__ = ["ConfigMixin", "boolean", "choice", "integer", "is_int", "is_sequence", "number",
           "renamed", "seed", "sequence", "unknown"]


def is_int(v: Any) -> bool:
    """True for Python / numpy integers, False for bools."""
    import numpy as np

    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _where(owner: str, name: str) -> str:
    return f"{owner}.{name}" if owner else name


def number(owner: str, name: str, v: Any, *, low: float | None = None,
           high: float | None = None, low_open: bool = False, high_open: bool = False) -> float:
    """A finite real number in [low, high] (open ends where asked); returns it as float."""
    import numpy as np

    ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
        v, (bool, np.bool_))
    if ok:
        f = float(v)
        ok = math.isfinite(f)
        if ok and low is not None:
            ok = f > low if low_open else f >= low
        if ok and high is not None:
            ok = f < high if high_open else f <= high
    if not ok:
        lo = "" if low is None else (f" > {low:g}" if low_open else f" >= {low:g}")
        hi = "" if high is None else (f" < {high:g}" if high_open else f" <= {high:g}")
        rng = " and".join(s for s in (lo, hi) if s)
        raise ConfigError(f"{_where(owner, name)} must be a finite number{rng}, got {v!r}")
    return float(v)


def integer(owner: str, name: str, v: Any, *, low: int | None = None,
            high: int | None = None) -> int:
    """An integer (not a bool) in [low, high]."""
    if not (is_int(v) and (low is None or v >= low) and (high is None or v <= high)):
        lo = "" if low is None else f" >= {low}"
        hi = "" if high is None else f" <= {high}"
        rng = " and".join(s for s in (lo, hi) if s)
        raise ConfigError(f"{_where(owner, name)} must be an integer{rng}, got {v!r}")
    return int(v)


def boolean(owner: str, name: str, v: Any) -> bool:
    """A real bool (``True`` / ``False``, numpy bools included), never a string or a number."""
    import numpy as np

    if not isinstance(v, (bool, np.bool_)):
        raise ConfigError(f"{_where(owner, name)} must be true or false, got {v!r}")
    return bool(v)


def choice(owner: str, name: str, v: Any, choices: Iterable[str]) -> str:
    """One of ``choices``."""
    choices = tuple(choices)
    if not (isinstance(v, str) and v in choices):
        raise ConfigError(f"unknown {_where(owner, name)} {v!r}; choose from "
                          f"{', '.join(choices)}")
    return v


def seed(where: str, v: Any) -> int | None:
    """A seed: ``None`` or an integer >= 0 (numpy integers too; not a bool, float or string)."""
    if v is None:
        return None
    if not (is_int(v) and v >= 0):
        raise ConfigError(f"{where}: seed must be None or an integer >= 0, got {v!r}")
    return int(v)


def is_sequence(v: Any) -> bool:
    """Whether ``v`` is a collection of items (a list, tuple, range, array; not a string,
    whose letters would read as items, nor a scalar)."""
    return hasattr(v, "__iter__") and not isinstance(v, str | bytes)


def sequence(owner: str, name: str, v: Any) -> list:
    """``v`` as a list (:func:`is_sequence`), else a ConfigError naming it."""
    if not is_sequence(v):
        raise ConfigError(f"{_where(owner, name)} must be a list, got {v!r}")
    return list(v)


def unknown(where: str, what: str, name: str, known: Iterable[str]) -> ConfigError:
    """The error for an unknown ``what`` (``"knob"``, ``"key"``, ...) ``name`` of ``where``:
    it names the value, the nearest known name when it is a near miss (``difflib``) and
    every known one. Returned, for the caller to raise."""
    import difflib

    known = sorted(known)
    near = difflib.get_close_matches(str(name), known, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return ConfigError(f"{where}: unknown {what} {name!r}{hint} (known: {', '.join(known)})")


def renamed(where: str, new_name: str, new: Any, old_name: str, old: Any, default: Any) -> Any:
    """The value of a keyword renamed from ``old_name`` to ``new_name`` (``None`` = not given).

    The old name still works with a :class:`DeprecationWarning`; giving both is an error.
    """
    import warnings

    if old is None:
        return default if new is None else new
    if new is not None:
        raise ConfigError(f"{where}: {old_name} is the deprecated name of {new_name}; give "
                          f"only {new_name}, got both ({new_name}={new!r}, {old_name}={old!r})")
    warnings.warn(f"{where}: {old_name} is deprecated, use {new_name}", DeprecationWarning,
                  stacklevel=3)
    return old


class ConfigMixin:
    """``replace`` / ``to_dict`` / ``from_dict`` for the frozen run configurations
    (:class:`~mlccst_env.experiments.RolloutConfig`,
    :class:`~mlccst_env.training.TrainConfig`): one JSON-able dict layout, and an unknown key
    is an error naming it."""

    #: what the config is called in messages
    config_kind = "config"
    #: old key -> new key, still read by :meth:`from_dict` with a DeprecationWarning
    renamed_keys: dict[str, str] = {}

    def replace(self, **changes):
        import dataclasses

        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples become lists); the inverse of :meth:`from_dict`."""
        import dataclasses

        d = dataclasses.asdict(self)  # type: ignore[call-overload]
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, data):
        """Rebuild from :meth:`to_dict` output; an unknown key raises :class:`ConfigError`, a
        renamed one (:attr:`renamed_keys`) is read with a :class:`DeprecationWarning`."""
        import dataclasses
        from collections.abc import Mapping

        if not isinstance(data, Mapping):
            raise ConfigError(f"a {cls.config_kind} must be a JSON object (a mapping), got "
                              f"{type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        data = dict(data)
        for old, new in cls.renamed_keys.items():
            if old in data:
                data[new] = renamed(cls.config_kind, new, data.get(new), old, data.pop(old),
                                    None)
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"unknown {cls.config_kind} key(s) {unknown}; known: "
                              f"{', '.join(sorted(names))}")
        return cls(**data)
