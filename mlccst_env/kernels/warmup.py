"""Compile (or load from the on-disk cache) every kernel once, with the argument types the
filter uses: float64 C-contiguous points, int64 edges, Python / numpy scalars.

``python -m mlccst_env.kernels`` runs it (in parallel processes when the cache is cold) and
prints the seconds per kernel; run it once after installing (e.g. in the Makefile's install
step) so the first filter call of ``make demo`` loads cached machine code instead of
compiling (see the package README).

The kernels are the list :data:`ENTRIES` (its table is :mod:`._warm_entries`). To add a
kernel, append an :class:`Entry` there: its name, the dispatcher, one call with the
package's argument types (a function of the shared :class:`Fixture`) and its cold compile
seconds measured by ``benchmarks/bench_kernels.py`` (they schedule the processes and give
the first-use line its estimate, :mod:`._notice`)::

    Entry("my_kernel", K.my_kernel, lambda f: K.my_kernel(f.x, f.obs, 0.5), 1.0)

(``K`` is the kernels package: the table names each kernel as the package exports it.)

A kernel whose arguments come from package objects can call the package instead (see
``rollout``). Every dispatcher exported by the package must have an entry
(``tests/test_kernels.py``).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pkgutil
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from . import _notice
from ._warm_entries import ENTRIES, Entry, Fixture, fixture

__all__ = ["ENTRIES", "FILTER_KERNELS", "Entry", "Fixture", "warmup"]

FILTER_KERNELS = ("candidate_graph", "barrier_rows", "verify_step")


def entry_names(which: str | Sequence[str] = "all") -> tuple[str, ...]:
    """``"filter"``: :data:`FILTER_KERNELS`; ``"all"`` / ``"rollout"``: every entry; or the
    given names."""
    if isinstance(which, str):
        if which == "filter":
            return FILTER_KERNELS
        if which in ("all", "rollout"):
            return tuple(e.name for e in ENTRIES)
        which = (which,)
    known = {e.name for e in ENTRIES}
    unknown = [n for n in which if n not in known]
    if unknown:
        raise ValueError(f"no warm-up entry {unknown}; known: {sorted(known)}")
    return tuple(which)


def is_cached(entry: Entry) -> bool:
    """Whether numba's on-disk index of ``entry.kernel`` lists a current compile (a cheap
    hint: it may still be for other argument types, which then compile)."""
    try:
        return bool(entry.kernel._cache._cache_file._load_index())
    except Exception:
        return False


def _run(names: Sequence[str], bar: Any = None) -> dict[str, float]:
    """Seconds (wall) of the first call of each named entry in this process."""
    by_name = {e.name: e for e in ENTRIES}
    f = fixture()
    out = {}
    for name in names:
        if bar is not None:
            bar.set_postfix_str(name, refresh=True)
        t0 = time.perf_counter()
        by_name[name].call(f)
        out[name] = time.perf_counter() - t0
        if bar is not None:
            bar.update(1)
    return out


def package_dispatchers() -> dict[str, Any]:
    """Every numba dispatcher defined in this package's modules, by ``module.name``."""
    from numba.core.registry import CPUDispatcher

    pkg = sys.modules[__package__]
    out = {}
    for m in pkgutil.iter_modules(pkg.__path__):
        if m.name.startswith("__"):
            continue
        mod = importlib.import_module(f"{__package__}.{m.name}")
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.__module__ == mod.__name__:
                out[f"{m.name}.{name}"] = obj
    return out


def extra_specialisations() -> list[str]:
    """Dispatchers of this package compiled (in this process) for more than one signature or
    for a literal one: each is a second cold compile. A literal comes from a constant passed
    from compiled code (``f(x, True)``, ``g(-1)``): pass ``np.bool_(True)``, ``np.int64(-1)``.
    (``reserve`` / ``reserve2`` are generic by design: one per dtype.)"""
    out = []
    for name, d in package_dispatchers().items():
        sigs = [tuple(s) for s in d.overloads]
        literal = [s for s in sigs if any("Literal" in str(t) for t in s)]
        if name.startswith("_grid.reserve"):
            sigs = literal
        if len(sigs) > 1 or literal:
            width = max(len(s) for s in sigs)
            diff = [k for k in range(width)
                    if len({str(s[k]) if k < len(s) else "-" for s in sigs}) > 1
                    or any("Literal" in str(s[k]) for s in sigs if k < len(s))]
            args = "; ".join(f"argument {k}: " + " / ".join(
                sorted({str(s[k]) if k < len(s) else "-" for s in sigs})) for k in diff)
            out.append(f"{name} ({len(sigs)} signatures; {args})")
    return out


@contextlib.contextmanager
def _serialised_cache_saves() -> Iterator[None]:
    """While warm-up processes compile side by side, one saves to numba's cache at a time.

    Numba's save reads a function's index, adds the new signature and writes it back; two
    processes saving *different* signatures of one function at once can each pick the same
    data file name, and an index could then name a file holding the other signature's code.
    The warm-up compiles one signature per kernel, but a kernel that calls another with
    other argument types (a literal constant) would make one; a lock file in the cache
    directory (POSIX ``fcntl``; elsewhere nothing is locked) rules it out."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    path = os.path.join(_notice.cache_dir(), "mlccst_kernels.lock")
    try:
        lock = open(path, "a")  # noqa: SIM115 - held for the whole block
    except OSError:
        yield
        return
    patched = []

    def locked(save: Callable) -> Callable:
        def run(sig: Any, cres: Any) -> Any:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                return save(sig, cres)
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
        return run

    for d in package_dispatchers().values():
        cache = getattr(d, "_cache", None)
        if cache is not None and hasattr(cache, "save_overload"):
            cache.save_overload = locked(cache.save_overload)
            patched.append(cache)
    try:
        yield
    finally:
        for cache in patched:
            del cache.save_overload  # back to the class's method
        lock.close()


def _worker(names: Sequence[str]) -> tuple[dict[str, float], list[str]]:
    """Run in a warm-up process: compile ``names``; return their seconds and any extra
    specialisations."""
    with _notice.quiet(), _serialised_cache_saves():
        times = _run(names)
    return times, extra_specialisations()


def _schedule(names: Sequence[str]) -> list[list[str]]:
    """The named entries as tasks (one per group, list order inside), longest first."""
    by_name = {e.name: e for e in ENTRIES}
    groups: dict[str, list[str]] = {}
    for name in names:
        e = by_name[name]
        groups.setdefault(e.group or e.name, []).append(name)
    return sorted(groups.values(), key=lambda t: -sum(by_name[n].seconds for n in t))


def _parallel(names: Sequence[str], jobs: int, bar: Any) -> tuple[dict[str, float], list[str]]:
    """Compile the named entries in ``jobs`` spawned processes: the longest ready task next,
    a task ready when the tasks of its entries' ``after`` are done."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    by_name = {e.name: e for e in ENTRIES}
    pending = _schedule(names)
    needs = {id(t): {a for n in t for a in by_name[n].after if a in names and a not in t}
             for t in pending}
    done: set[str] = set()
    out: dict[str, float] = {}
    extra: set[str] = set()
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that may hold numba
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        running: dict[Any, list[str]] = {}
        while pending or running:
            for task in [t for t in pending if needs[id(t)] <= done]:
                if len(running) >= jobs:
                    break
                pending.remove(task)
                running[pool.submit(_worker, task)] = task
            if not running:  # an unmet 'after' (not in this run): run the rest anyway
                needs = {k: set() for k in needs}
                continue
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                task = running.pop(fut)
                times, more = fut.result()
                out.update(times)
                extra.update(more)
                done.update(task)
                if bar is not None:
                    bar.set_postfix_str(",".join(task), refresh=False)
                    bar.update(len(task))
    return out, sorted(extra)


def default_jobs() -> int:
    """Processes for a cold warm-up: the idle cores (usable cores + 1 - the 1-minute load
    average, rounded), at least 1, at most 4. Each process compiles the helpers its kernels
    share again (measured: ~5-15 % more CPU in all than one process), so side by side pays
    only on idle cores; on a busy machine one process compiles everything."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    try:
        idle = round(cores + 1 - os.getloadavg()[0])
    except OSError:  # pragma: no cover - no load average
        idle = cores
    return max(1, min(cores, 4, idle))


def warmup(which: str | Sequence[str] = "all", jobs: int = 1,
           progress: bool = False) -> dict[str, float]:
    """Seconds (wall) of the first call of each kernel: ``"filter"`` the three kernels of one
    filter call (:data:`FILTER_KERNELS`), ``"all"`` every entry of :data:`ENTRIES` (or the
    given entry names), then for ``"all"`` / ``"rollout"`` a few filtered env steps of every
    method, both dynamics and both speed sets (``"rollout"``), so every argument type the
    package passes is compiled too.

    ``jobs > 1`` and a cold cache: the entries compile in that many fresh processes (spawned;
    each kernel's machine code lands in the on-disk cache), then this process loads them all
    (``"load"``) and runs the rollouts; the per-kernel figures are then the workers'. (The
    processes are spawned: a script calling this with ``jobs > 1`` needs the usual
    ``if __name__ == "__main__":`` guard.)
    ``progress``: a tqdm bar on stderr (instead of the first-use line of :mod:`._notice`)."""
    names = entry_names(which)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(names) + (which in ("all", "rollout")), unit="kernel",
                   desc="numba kernels", file=sys.stderr, leave=True)
    out: dict[str, float] = {}
    try:
        with _notice.quiet() if progress else contextlib.nullcontext():
            by_name = {e.name: e for e in ENTRIES}
            cold = [n for n in names if not is_cached(by_name[n])]
            if jobs > 1 and len(cold) > 1:
                times, extra = _parallel(cold, min(jobs, len(_schedule(cold))), bar)
                out.update(times)
                rest = _run(names)  # loads what the workers cached (compiles what they missed)
                if bar is not None:
                    bar.update(len(names) - len(cold))
                out.update({n: v for n, v in rest.items() if n not in times})
                out["load"] = sum(v for n, v in rest.items() if n in times)
                if extra:
                    import warnings

                    warnings.warn("kernels compiled for a second signature (a second cold "
                                  "compile each): " + " | ".join(extra), stacklevel=2)
            else:
                out.update(_run(names, bar))
            if which in ("all", "rollout"):
                if bar is not None:
                    bar.set_postfix_str("rollout", refresh=True)
                t0 = time.perf_counter()
                _rollouts()
                out["rollout"] = time.perf_counter() - t0
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


def _rollouts() -> None:
    """A few filtered steps of every method x dynamics x speed set on the built-in scenario
    (the package's own calls, so every specialisation it uses is in the cache)."""
    from ..experiments import RolloutConfig, run_rollout

    for dynamics in ("single_integrator", "unicycle"):
        for method in ("mlccst", "mccst", "fixed"):
            for speed_limit in ("polygon", "box"):
                config = RolloutConfig(num_robots=8, method=method, dynamics=dynamics, steps=3,
                                       params={"speed_limit": speed_limit})
                run_rollout(config, progress=False)
