"""Drop stale on-disk numba caches of this package when any kernel source file changed.

Numba keys a cached function on the source file that defines it, not on the helpers it calls
from other files ("cache invalidation fails to recognise changes in symbols defined in a
different file", numba's caching notes). A kernel compiled against an old ``_primitives``
would load stale. So at import the package hashes the contents of all its modules and, when
the hash differs from the stamp stored next to the cache, removes the cached ``.nbi`` /
``.nbc`` files there (numba tolerates missing cache files, also in parallel workers).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from pathlib import Path

_STAMP = "mlccst_kernels.stamp"


def sources_digest() -> str:
    """SHA-1 over the names and contents of the package's ``.py`` files."""
    h = hashlib.sha1()
    for f in sorted(Path(__file__).parent.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def invalidate_stale(dispatcher) -> bool:
    """Remove the cache files in ``dispatcher``'s cache directory when the sources changed
    since they were written; return whether anything was removed."""
    path = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)
    if not path:
        return False
    digest = sources_digest()
    stamp = os.path.join(path, _STAMP)
    if not os.path.isdir(path):  # nothing cached yet: what gets cached now is current
        with contextlib.suppress(OSError):
            os.makedirs(path, exist_ok=True)
    try:
        with open(stamp) as fh:
            if fh.read() == digest:
                return False
    except OSError:
        pass
    removed = False
    names = os.listdir(path) if os.path.isdir(path) else []
    for ext in (".nbi", ".nbc"):  # indexes first: a process then sees a miss, not a lost file
        for name in names:
            if name.endswith(ext):
                with contextlib.suppress(OSError):
                    os.remove(os.path.join(path, name))
                    removed = True
    with contextlib.suppress(OSError):
        tmp = f"{stamp}.{os.getpid()}"
        with open(tmp, "w") as fh:
            fh.write(digest)
        os.replace(tmp, stamp)
    return removed
