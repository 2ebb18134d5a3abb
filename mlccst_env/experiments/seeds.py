"""Seeds on the command line: :func:`parse_seeds`, the one syntax of every ``--seeds`` option
(``mlccst maps``, ``mlccst eval``, ``benchmarks/generated_maps.py``).

===============  ==============================  ============================================
text             seeds                           note
===============  ==============================  ============================================
``7``            7                               one seed (an integer >= 0)
``0:12``         0, 1, ..., 11                   ``LO:HI``: HI excluded, as Python's slices
``100-119``      100, 101, ..., 119              ``LO-HI``: HI included
``1,5,9``        1, 5, 9                         a comma list; its parts may be ranges
                                                 (``0:3,10-11`` is 0, 1, 2, 10, 11)
``test``         a named set                     where the command has them (``mlccst eval``:
                                                 ``test``, ``selection``), alone
===============  ==============================  ============================================

Seeds keep the order given; an empty range (``5:5``, ``5-4``), a negative seed or a seed
given twice is a :class:`~mlccst_env.errors.ConfigError` naming the option and the text.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ..errors import ConfigError

__all__ = ["SEEDS_SYNTAX", "parse_seeds"]

#: the syntax in a few words (the ``--help`` texts and the error messages)
SEEDS_SYNTAX = "LO:HI (HI excluded), LO-HI (HI included), one seed, or a comma list of those"


def parse_seeds(text: str, option: str = "--seeds",
                named: Mapping[str, Sequence[int]] | None = None) -> tuple[int, ...]:
    """The seeds ``text`` names (module docstring); ``named``: the seed sets the command
    accepts by name (``{"test": TEST_SEEDS, ...}``), none by default. ``option`` is the
    option named in an error."""
    named = dict(named or {})
    text = str(text).strip()
    if text in named:
        return tuple(int(s) for s in named[text])
    names = "".join(f", {n!r}" for n in named)
    expected = f"{option} expects {SEEDS_SYNTAX}{names}"
    seeds: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        try:
            if ":" in part:
                lo, hi = (int(v) for v in part.split(":"))
                got = range(lo, hi)
            elif "-" in part.lstrip("-"):
                lo, hi = (int(v) for v in part.split("-"))
                got = range(lo, hi + 1)
            else:
                lo = int(part)
                got = range(lo, lo + 1)
        except ValueError:
            raise ConfigError(f"{expected}, got {text!r}") from None
        if lo < 0:
            raise ConfigError(f"{option}: seeds are integers >= 0, got {text!r}")
        if not len(got):
            where = f" in {text!r}" if part != text else ""
            raise ConfigError(f"{option}: {part!r}{where} names no seed (LO:HI excludes HI, "
                              f"LO-HI includes it)")
        seeds.extend(got)
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        raise ConfigError(f"{option} {text!r} names seed {twice[0]} twice")
    return tuple(seeds)
