"""Generated maps made ahead in worker processes: :class:`MapPrefetcher`.

An env on ``scenario="random"`` (a new generated map at every reset) spends most of a reset
in the generator (about 7 ms a map at N = 8, ``scenarios.layout``: many small numpy and
kernel calls under the GIL, so a thread would not overlap them). The map of the next
unseeded reset is known as soon as a reset is done: the env's generator is used only at
resets, so its next draw (the next map's seed) can be read from a copy of it
(:func:`next_map_seed`). A prefetcher makes that map
in a worker process while the env steps, and the reset takes it instead of generating it.
The worker builds the parts of the map's scene a reset builds first too (the navigation
roadmap, the boundary samples and their cell list: :data:`SCENE_PARTS`), which the reset then
finds built.

A map is a pure function of its seed, so a prefetched map is the map the env would have made
itself (pickled arrays, bit for bit); a seed that was not asked for ahead (``reset(seed=S)``)
is generated in the env as before, and a worker that fails or dies is no error: the env makes
the map itself and the prefetcher stops asking. Workers start with ``spawn`` (no fork of a
process that holds torch's or numba's threads), ignore SIGINT (Ctrl-C reaches the main
process, which shuts them down) and end with :meth:`close` or the interpreter. As with any
``spawn`` worker (PyTorch's ``DataLoader(num_workers=...)``, SB3's ``SubprocVecEnv``), a
script that uses one must keep its top-level work under ``if __name__ == "__main__":``: a
worker imports the script's module before it starts (``mlccst train`` is such an entry
point).
"""

from __future__ import annotations

import copy
import dataclasses
import multiprocessing
import signal
from concurrent.futures import Future, ProcessPoolExecutor

import numpy as np

from .. import validation as V
from .knobs import FRESH_SEEDS, MapGenerator
from .spec import Scenario

__all__ = ["MapPrefetcher", "next_map_seed", "take_or_generate"]


def next_map_seed(rng: np.random.Generator) -> int:
    """The map seed an env's next unseeded reset draws from its generator ``rng`` (the draw
    ``LOSCoordinationEnv`` makes first at a reset of ``scenario="random"``), read from a copy:
    ``rng`` itself does not move."""
    return int(copy.deepcopy(rng).integers(FRESH_SEEDS))


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


#: the parts of a map's :class:`~mlccst_env.world.scene.Scene` a worker builds beside the
#: map: what a reset on it builds first (the roadmap is most of it)
SCENE_PARTS = ("samples", "sample_grid", "task_regions", "roadmap")


def _generate(maps: MapGenerator, seed: int) -> tuple[Scenario, dict, list[bool]]:
    """In a worker: the map of ``seed`` without its private caches, its scene's
    :data:`SCENE_PARTS` and their arrays' writeable flags (pickling loses them)."""
    from ..world.scene import scene

    sc = maps.generate(seed)
    sn = scene(sc)
    parts = {k: getattr(sn, k) for k in SCENE_PARTS}
    flags = [a.flags.writeable for a in _arrays(parts)]
    _walk(sc, strip=True)
    return sc, parts, flags


def _arrays(obj):
    """The arrays reachable from ``obj`` through dicts, tuples, lists and plain objects'
    attributes, in a fixed order; dataclasses (the map's own fields, :func:`_walk`'s) are
    not entered."""
    if isinstance(obj, np.ndarray):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _arrays(v)
    elif isinstance(obj, (tuple, list)):
        for v in obj:
            yield from _arrays(v)
    elif hasattr(obj, "__dict__") and not dataclasses.is_dataclass(obj) \
            and not isinstance(obj, type):
        yield from _arrays(vars(obj))


def _walk(obj, strip: bool) -> None:
    """Over ``obj``'s dataclass fields and the dataclasses and tuples they hold: ``strip``
    drops the private caches kept beside the fields (``_kernel_arrays``, ``groups``, ...:
    each is rebuilt on first use, as for a map made here), else the fields' arrays are made
    read-only again, as the constructors leave them (unpickled arrays come back writable)."""
    if isinstance(obj, np.ndarray):
        if not strip:
            obj.setflags(write=False)
    elif isinstance(obj, tuple):
        for v in obj:
            _walk(v, strip)
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        names = [f.name for f in dataclasses.fields(obj)]
        if strip:
            for key in [k for k in vars(obj) if k not in names]:
                del obj.__dict__[key]
        for name in names:
            _walk(getattr(obj, name), strip)


class MapPrefetcher:
    """Maps of ``maps`` made ahead in ``workers`` processes (module docstring).

    :param maps: the generator the env draws its maps from.
    :param workers: worker processes (1 keeps the second core of a 2-core machine busy).
    :param limit: at most this many maps asked for and not taken yet (the oldest are
        dropped beyond it).
    :ivar hits: resets that took a prefetched map; ``misses``: resets that made their own.
    """

    def __init__(self, maps: MapGenerator, workers: int = 1, limit: int = 4096):
        if not isinstance(maps, MapGenerator):
            raise TypeError(f"MapPrefetcher needs a MapGenerator, got {type(maps).__name__}")
        self.maps = maps
        self.workers = V.integer("MapPrefetcher", "workers", workers, low=1)
        self.limit = V.integer("MapPrefetcher", "limit", limit, low=1)
        self._pool: ProcessPoolExecutor | None = None
        self._pending: dict[int, Future] = {}
        self._broken = False
        self.hits = 0
        self.misses = 0

    def ahead(self, seed: int) -> None:
        """Start making the map of ``seed`` (once; nothing after a worker failed)."""
        if self._broken or seed in self._pending:
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_ignore_sigint)
        while len(self._pending) >= self.limit:
            self._pending.pop(next(iter(self._pending))).cancel()
        try:
            self._pending[seed] = self._pool.submit(_generate, self.maps, int(seed))
        except RuntimeError:  # the pool broke or shut down: the env makes its own maps
            self._broken = True

    def take(self, seed: int) -> Scenario | None:
        """The map of ``seed`` if it was asked for ahead (waiting for it if need be), else
        None (the caller generates it)."""
        fut = self._pending.pop(seed, None)
        if fut is None:
            self.misses += 1
            return None
        try:
            sc, parts, flags = fut.result()
        except Exception:  # noqa: BLE001 - a worker's failure is the env's own work then
            self._broken = True
            self.misses += 1
            return None
        _walk(sc, strip=False)
        for a, writeable in zip(_arrays(parts), flags, strict=True):
            if not writeable:  # unpickled arrays come back writable
                a.setflags(write=False)
        from ..world.scene import scene

        scene(sc).__dict__.update(parts)  # the scene as the worker built it
        self.hits += 1
        return sc

    def close(self) -> None:
        """Stop the workers (maps asked for and not taken are dropped)."""
        for fut in self._pending.values():
            fut.cancel()
        self._pending.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __getstate__(self):
        raise TypeError("a MapPrefetcher holds worker processes and is not pickled")


def take_or_generate(prefetch: MapPrefetcher | None, maps: MapGenerator, seed: int) -> Scenario:
    """The map of ``seed``: the one ``prefetch`` made ahead, else ``maps.generate(seed)``."""
    made = prefetch.take(seed) if prefetch is not None else None
    return made if made is not None else maps.generate(seed)
