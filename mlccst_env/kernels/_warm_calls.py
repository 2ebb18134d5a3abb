"""The warm-up calls (:mod:`.warmup`) of the kernels whose arguments come from package
objects: a filter's fast path, the batched filter and advance, the unicycle rows."""

from __future__ import annotations

from typing import Any

import numpy as np

from .fused_filter import FILTER_ARGS, filter_batch, stack_filters
from .nominal import nominal_commands
from .unicycle import unicycle_rows

__all__ = ["advance_call", "batch_call", "commands_call", "filter_call", "nominal_call",
           "unicycle_rows_call"]


def _i(n: int) -> np.ndarray:
    return np.arange(n, dtype=np.int64)


def _filter(f: Any):
    from ..shield import MLCCSTFilter

    return MLCCSTFilter(f.obstacles, _i(len(f.x)), method="mlccst")


def filter_call(f: Any) -> None:
    """One call of a filter's compiled fast path (:func:`.fused_filter.filter_fast`)."""
    _filter(f)(f.x, np.full_like(f.x, 0.05))


def batch_call(f: Any) -> None:
    """One call of :func:`.fused_filter.filter_batch` on two copies (as ``BatchShield``)."""
    filt = _filter(f)
    n = len(f.x)
    x = np.stack([f.x, f.x])
    maps = stack_filters([filt.fast_path.args])
    a, lens = maps.arrays, maps.lengths
    zero = np.zeros(2, dtype=np.int64)  # no stored trees, both copies on the one map
    filter_batch(x, np.full_like(x, 0.05), np.zeros((2, 0, 2)), filt.groups, filt._sizes,
                 np.full((2, n - 1, 2), -1, dtype=np.int64), zero, zero, zero, a["obs"],
                 lens["obs"], a["sgrid"], lens["sgrid"],
                 *(a[k] for k in FILTER_ARGS[2:]))


def advance_call(f: Any, **options: Any) -> None:
    """One call of :func:`.env_step.env_batch` on two copies of the built-in scenario (as
    ``envs.batch.BatchAdvance``, the package's own call), with the env's ``options``."""
    from .. import parallel_env
    from ..envs.batch import BatchAdvance

    envs = [parallel_env(num_robots=4, max_cycles=3, **options).unwrapped for _ in range(2)]
    for k, e in enumerate(envs):
        e.reset(seed=k)
    adv = BatchAdvance.build(envs)
    assert adv is not None
    adv.advance(np.zeros((2, 4, 2)), np.ones(2, dtype=np.bool_))


def nominal_call(f: Any) -> None:
    """One call of :func:`.nominal.nominal_batch` (the advance of two copies under the escape
    controller: ``envs.batch_nominal.BatchNominal`` plans them)."""
    advance_call(f, nominal="escape", progress_clock=True, scripted=True)


def unicycle_rows_call(f: Any) -> None:
    """One call of :func:`.unicycle.unicycle_rows` on the barrier rows' types."""
    r = len(f.x)
    unicycle_rows(_i(r), f.x.copy(), -_i(r), f.x.copy(), f.x[:, 0].copy(),
                  np.zeros(r, dtype=np.int8), _i(r), f.x, 4, 5, 0.05, True, 0.0, f.verts)


def commands_call(f: Any) -> None:
    """One call of :func:`.nominal.nominal_commands` on one copy (as ``BatchNominal``'s
    sub-goal actions: a fresh target array, the kept LOS graph)."""
    zero = np.zeros(1, dtype=np.int64)  # the one copy plays map 0
    nominal_commands(f.x[None].copy(), zero, np.zeros((1, len(f.x)), dtype=np.int64),
                     np.zeros((1, 1), dtype=np.bool_), f.x[None] + 0.0, f.x[None] + 0.0,
                     f.edges[None].copy(), zero + len(f.edges), np.zeros(9))
