"""daqp called from compiled code: :func:`daqp_solve`, the same C function ``daqp.solve`` calls.

``daqp.solve`` (the Python binding, a Cython module) fills three C structs and calls
``daqp_quadprog(&result, &problem, &settings)``, which its shared library exports. The compiled
filter (:mod:`.fused_filter`) packs the same structs into int64 buffers and makes the same
call, so its answers are daqp's to the last bit (``tests/test_fused_filter.py``), without a
Python round trip per working-set QP.

The structs' layout is the binary's, not an API: it was read off daqp 0.11.0 (the settings by
``daqp_default_settings``, the problem and result in a debugger while ``daqp.solve`` ran) and
is used only for the versions in :data:`VERIFIED_VERSIONS`, and only after
:func:`bridge_ready` has solved a fixed set of random QPs both ways and found every answer and
exit flag identical. Otherwise the compiled filter hands every call that needs a QP to the
Python path (one warning says so), which calls ``daqp.solve`` as before: slower, never wrong.

Layouts (x86-64 and aarch64, LP64; offsets in bytes)::

    DAQPProblem  (80): n i32 @0, m i32 @4, ms i32 @8, H @16, f @24, A @32, bupper @40,
                       blower @48, sense (i32 *) @56, break_points @64, nh i32 @72,
                       problem_type i32 @76
    DAQPResult   (64): x @0, lam @8, fval @16, soft_slack @24, exitflag i32 @32, iter @36,
                       nodes @40, solve_time @48, setup_time @56
    DAQPSettings (136): doubles primal_tol @0 ... with cycle_tol i32 @40, iter_limit i32 @44
                       (what ``daqp_default_settings`` writes, then the package's options)

Buffers are zeroed and larger than the structs, so a field a newer release appends reads 0.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import warnings
from typing import Any

import llvmlite.binding as llvm
import numpy as np
from numba import njit, types

from ..errors import interrupt_of
from ._grid import JIT

__all__ = ["VERIFIED_VERSIONS", "bridge_ready", "daqp_settings", "daqp_solve"]

#: daqp releases whose struct layout the bridge was checked against (see the module docstring)
VERIFIED_VERSIONS = ("0.11.0",)
#: the package's daqp options, here and through Python (``shield.qp.backends.SOLVER_OPTIONS``)
PRIMAL_TOL, ITER_LIMIT = 1e-10, 5000

_SETTINGS_WORDS = 32  # 256 bytes >= sizeof(DAQPSettings) = 136
_STRUCT_WORDS = 16    # 128 bytes >= sizeof(DAQPProblem) = 80, sizeof(DAQPResult) = 64


def _library_path() -> str | None:
    try:
        import daqp
    except ImportError:  # pragma: no cover - daqp is a core dependency
        return None
    return daqp.__file__


_PATH = _library_path()
if _PATH is not None:
    # the compiled code resolves ``daqp_quadprog`` by name, also when it is loaded from the
    # on-disk cache: the library must be in the process's symbol table first
    llvm.load_library_permanently(_PATH)

_quadprog: Any = types.ExternalFunction(
    "daqp_quadprog", types.void(types.voidptr, types.voidptr, types.voidptr))


def daqp_settings(primal_tol: float = PRIMAL_TOL, iter_limit: int = ITER_LIMIT) -> np.ndarray:
    """The settings struct (int64 words) for :func:`daqp_solve`: daqp's defaults, as
    ``daqp_default_settings`` writes them, with the package's ``primal_tol`` and
    ``iter_limit`` (what ``daqp.solve(..., primal_tol=..., iter_limit=...)`` passes)."""
    words = np.zeros(_SETTINGS_WORDS, dtype=np.int64)
    if _PATH is not None:
        ctypes.CDLL(_PATH).daqp_default_settings(ctypes.c_void_p(words.ctypes.data))
    words.view(np.float64)[0] = primal_tol
    words.view(np.int32)[11] = iter_limit
    return words


@njit(**JIT)
def daqp_solve(H: np.ndarray, f: np.ndarray, A: np.ndarray, bupper: np.ndarray,
               blower: np.ndarray, settings: np.ndarray):
    """``daqp.solve(H, f, A, bupper, blower, zeros)`` with ``settings``
    (:func:`daqp_settings`): ``(x (n,), exitflag)``. All arrays C-contiguous float64;
    ``len(bupper) - len(A)`` leading entries bound x itself (daqp's layout)."""
    n = f.shape[0]
    m = bupper.shape[0]
    x = np.empty(n)
    lam = np.empty(max(m, 1))
    sense = np.zeros(max(m, 1), dtype=np.int32)
    prob = np.zeros(_STRUCT_WORDS, dtype=np.int64)
    prob[0] = n | (m << 32)
    prob[1] = m - A.shape[0]
    prob[2] = H.ctypes.data
    prob[3] = f.ctypes.data
    if A.shape[0] > 0:
        prob[4] = A.ctypes.data
    if m > 0:
        prob[5] = bupper.ctypes.data
        prob[6] = blower.ctypes.data
        prob[7] = sense.ctypes.data
    res = np.zeros(_STRUCT_WORDS, dtype=np.int64)
    res[0] = x.ctypes.data
    if m > 0:
        res[1] = lam.ctypes.data
    _quadprog(res.ctypes.data, prob.ctypes.data, settings.ctypes.data)
    flag = np.int64(np.int32(res[4] & 0xFFFFFFFF))
    # numba frees an array after its last use: these reads keep every buffer the C call
    # writes alive until it has returned
    alive = prob[0] + res[0] + sense[0] + np.int64(lam[0] == lam[0])
    if alive == -1:  # pragma: no cover - never true; only keeps the reads
        flag = flag + 0
    return x, flag


_READY: list[bool] = []


def _self_test(settings: np.ndarray, count: int = 200) -> bool:
    """Random QPs of the filter's kind (H = I, simple bounds, up to 16 variables and 30 rows;
    about half of them infeasible) solved by ``daqp.solve`` and by :func:`daqp_solve`:
    whether every exit flag and every optimal x is identical."""
    import daqp

    rng = np.random.default_rng(20261218)
    for _ in range(count):
        n, m = int(rng.integers(1, 17)), int(rng.integers(0, 31))
        H, f = np.eye(n), rng.normal(size=n)
        A = rng.normal(size=(m, n))
        bound = rng.uniform(0.1, 1.0)
        bu = np.concatenate([np.full(n, bound), rng.normal(size=m)])
        bl = np.concatenate([np.full(n, -bound), np.full(m, -1e30)])
        x1, _, e1, _ = daqp.solve(H, f, A, bu.copy(), bl.copy(), np.zeros(n + m, dtype=np.intc),
                                  primal_tol=PRIMAL_TOL, iter_limit=ITER_LIMIT)
        x2, e2 = daqp_solve(H, f, A, bu.copy(), bl.copy(), settings)
        if e1 != e2 or (e1 > 0 and not np.array_equal(x1, x2)):
            return False
    return True


def bridge_ready() -> bool:
    """Whether :func:`daqp_solve` may be used in this process: daqp is a release in
    :data:`VERIFIED_VERSIONS` and the self-test passed (run once, at first use). A daqp whose
    ``solve`` raises or answers in another shape fails the self-test: the bridge is off, one
    ``RuntimeWarning`` names the reason, and the filter solves through Python (where a
    solver fault inside a step is a reported fallback, never an exception)."""
    if not _READY:
        ok, why = False, ""
        try:
            version = importlib.metadata.version("daqp")
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover
            version = "missing"
        if _PATH is None:  # pragma: no cover
            why = "daqp is not installed"
        elif version not in VERIFIED_VERSIONS:
            why = f"daqp {version} is not one of the verified releases {VERIFIED_VERSIONS}"
        else:
            try:
                ok = _self_test(daqp_settings())
                why = "" if ok else f"daqp {version} gave different answers through the bridge"
            except Exception as exc:  # noqa: BLE001 - a broken daqp turns the bridge off
                interrupt = interrupt_of(exc)
                if interrupt is not None:  # Ctrl-C during the test: not daqp's fault, and
                    raise interrupt from None  # the next call tests again
                ok = False
                why = (f"daqp {version} failed the bridge's self-test: {type(exc).__name__}: "
                       f"{' '.join(str(exc).split())[:160]}")
        if not ok:
            warnings.warn(f"mlccst_env: the daqp C bridge is off ({why}); the filter calls "
                          "daqp through Python: slower, and a solver fault is reported as a "
                          "fallback, never raised", RuntimeWarning, stacklevel=2)
        _READY.append(ok)
    return _READY[0]
