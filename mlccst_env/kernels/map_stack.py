"""The constants of P maps stacked on a leading map axis, for the kernels that step copies on
maps of their own in one call (:func:`.env_step.env_batch`, :func:`.fused_filter.filter_batch`).

A map's kernel arguments are arrays and tuples of arrays (the packed obstacles, the sample
grid). :class:`MapStack` stacks each of them over the maps: an array whose length varies by
map (``"rows"`` in the layout: edges, polygons, samples, roadmap nodes) is padded to a
capacity with room to spare and its per-map lengths kept beside it (``lengths[name]`` (P, R)
int64, one column per such array of the argument); a fixed-shape one (``None``: a grid's
origin, the scalars) is stacked as it is. The kernels slice map p's rows back
(``a[p, :lengths[p, r]]``: a C-contiguous view, so the same compiled helpers run on it and
give the same bits). :meth:`set` replaces one map's row in place, rebuilding the stack when
the new map does not fit its capacities.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ._grid import HELPER

__all__ = ["OBSTACLE_LAYOUT", "SAMPLE_GRID_LAYOUT", "MapStack", "copy_rows", "map_obstacles",
           "map_samples"]

#: which entries of ``prepare_obstacles``' tuple vary in length by map (edges, offsets,
#: polygon boxes, the cell list's starts and items) and which do not (its origin, dims)
OBSTACLE_LAYOUT = ("rows", "rows", "rows", "rows", "rows", None, None, "rows", "rows")
#: the same for ``sample_grid``'s tuple (points, their indices, cell starts; origin, dims)
SAMPLE_GRID_LAYOUT = ("rows", "rows", "rows", None, None)
#: a rebuilt stack leaves this much room over its longest map (fewer rebuilds as maps come)
HEADROOM = 1.5


def _entries(value, kind) -> list[tuple[np.ndarray, Any]]:
    """The (array, kind) pairs of one argument (an array, or a tuple with a tuple layout)."""
    if isinstance(kind, tuple):
        if len(value) != len(kind):
            raise ValueError(f"a tuple argument of {len(value)} entries for a layout of "
                             f"{len(kind)}")
        return list(zip(value, kind, strict=True))
    return [(value, kind)]


class MapStack:
    """P maps' kernel arguments on a leading map axis (module docstring).

    :param maps: one dict per map, ``{name: array or tuple of arrays}``, the same names.
    :param layout: ``{name: kind}``, kind ``None`` (a fixed shape), ``"rows"`` (a length
        that varies by map) or a tuple of those for a tuple argument.
    :ivar arrays: ``{name: stacked array, or tuple of stacked arrays}``.
    :ivar lengths: ``{name: (P, R) int64}`` the per-map lengths of the ``"rows"`` entries of
        each argument that has any, in order.
    """

    def __init__(self, maps: list[dict], layout: dict):
        if not maps:
            raise ValueError("MapStack needs at least one map")
        self.layout = dict(layout)
        self._build(list(maps))

    @property
    def count(self) -> int:
        """P, the number of maps."""
        return len(self._maps)

    def capacity(self, name: str, entry: int = 0) -> int:
        """The padded length of a ``"rows"`` entry of argument ``name``."""
        value = self.arrays[name]
        a = value[entry] if isinstance(value, tuple) else value
        return int(a.shape[1])

    def _build(self, maps: list[dict]) -> None:
        """Stack ``maps`` afresh (all or nothing: a map that does not stack, a fixed entry
        of another shape, leaves the stack as it was and raises ``ValueError``)."""
        arrays: dict[str, Any] = {}
        lengths: dict[str, np.ndarray] = {}
        for name, kind in self.layout.items():
            per_map = [_entries(m[name], kind) for m in maps]
            stacked = []
            lens = []
            for e in range(len(per_map[0])):
                rows = [np.asarray(pm[e][0]) for pm in per_map]
                if per_map[0][e][1] == "rows":
                    longest = max(len(a) for a in rows)
                    cap = max(int(np.ceil(longest * HEADROOM)), 1)
                    out = np.zeros((len(rows), cap, *rows[0].shape[1:]), dtype=rows[0].dtype)
                    for p, a in enumerate(rows):
                        out[p, :len(a)] = a
                    lens.append([len(a) for a in rows])
                else:
                    out = np.ascontiguousarray(np.stack(rows))
                stacked.append(out)
            arrays[name] = tuple(stacked) if isinstance(kind, tuple) else stacked[0]
            if lens:
                lengths[name] = np.ascontiguousarray(np.array(lens, dtype=np.int64).T)
        self._maps, self.arrays, self.lengths = maps, arrays, lengths

    def set(self, p: int, m: dict) -> None:
        """Make ``m`` the map of row ``p`` (in place when it fits the capacities)."""
        if not 0 <= p < self.count:
            raise IndexError(f"map row {p} is not one of the stack's {self.count}")
        pairs = {name: _entries(m[name], kind) for name, kind in self.layout.items()}
        fits = True
        for name, entries in pairs.items():
            value = self.arrays[name]
            stacked = value if isinstance(value, tuple) else (value,)
            for (a, kind), s in zip(entries, stacked, strict=True):
                a = np.asarray(a)
                if kind == "rows":
                    fits = fits and len(a) <= s.shape[1] and a.shape[1:] == s.shape[2:]
                else:
                    fits = fits and a.shape == s.shape[1:]
        if not fits:
            maps = list(self._maps)
            maps[p] = m
            self._build(maps)
            return
        self._maps[p] = m
        for name, entries in pairs.items():
            value = self.arrays[name]
            stacked = value if isinstance(value, tuple) else (value,)
            r = 0
            for (a, kind), s in zip(entries, stacked, strict=True):
                a = np.asarray(a)
                if kind == "rows":
                    s[p, :len(a)] = a
                    self.lengths[name][p, r] = len(a)
                    r += 1
                else:
                    s[p] = a


def copy_rows(stack: MapStack | None, layout: dict, make, count: int, shared: bool,
              changed: list[int] | None) -> tuple[MapStack, np.ndarray, list[int]]:
    """The stack for ``count`` copies and each copy's row: one row for all when ``shared``
    (every copy on one map), else one per copy, where only the ``changed`` copies' rows are
    replaced when ``stack`` already has one per copy (``changed=None``: all of them).
    ``make(k)`` gives copy k's map. Returns ``(stack, rows (count,) int64, the copies whose
    row was built or replaced)``."""
    every = list(range(count))
    if shared:
        return MapStack([make(0)], layout), np.zeros(count, dtype=np.int64), every
    rows = np.arange(count, dtype=np.int64)
    if stack is None or stack.count != count or changed is None:
        return MapStack([make(k) for k in every], layout), rows, every
    for k in changed:
        stack.set(k, make(k))
    return stack, rows, list(changed)


@njit(**HELPER)
def map_obstacles(obs, lens, p: int):
    """Map ``p``'s packed obstacles (``prepare_obstacles``' tuple) from the stacked tuple
    ``obs`` and its lengths ``lens`` (P, 7) (:data:`OBSTACLE_LAYOUT`)."""
    n = lens[p]
    return (obs[0][p, :n[0]], obs[1][p, :n[1]], obs[2][p, :n[2]], obs[3][p, :n[3]],
            obs[4][p, :n[4]], obs[5][p], obs[6][p], obs[7][p, :n[5]], obs[8][p, :n[6]])


@njit(**HELPER)
def map_samples(sgrid, lens, p: int):
    """Map ``p``'s sample grid (``sample_grid``'s tuple) from the stacked tuple ``sgrid``
    and its lengths ``lens`` (P, 3) (:data:`SAMPLE_GRID_LAYOUT`)."""
    n = lens[p]
    return (sgrid[0][p, :n[0]], sgrid[1][p, :n[1]], sgrid[2][p, :n[2]], sgrid[3][p],
            sgrid[4][p])
