"""``python -m mlccst_env.kernels [filter|all|NAME ...] [--jobs N]``: compile (or load) every
kernel into numba's on-disk cache, with a progress bar; prints the seconds per kernel."""

import argparse
import sys
import time

from . import _notice
from .warmup import default_jobs, warmup

ap = argparse.ArgumentParser(prog="python -m mlccst_env.kernels", description=__doc__)
ap.add_argument("which", nargs="*", default=["all"],
                help="'filter' (the three kernels of one filter call), 'all' (every kernel and "
                     "a few rollouts; default) or entry names of warmup.ENTRIES")
ap.add_argument("--jobs", "-j", type=int, default=default_jobs(),
                help="processes compiling side by side when the cache is cold (default: the "
                     "idle cores, at most 4; 1 on a busy machine)")
ap.add_argument("--no-progress", action="store_true", help="no progress bar")
args = ap.parse_args()
which = args.which[0] if len(args.which) == 1 else args.which
print(f"mlccst_env: numba kernels cached in {_notice.cache_dir()}", file=sys.stderr)
t0 = time.perf_counter()
times = warmup(which, jobs=args.jobs, progress=not args.no_progress)
wall = time.perf_counter() - t0
print(", ".join(f"{k} {v:.2f} s" for k, v in times.items())
      + f"; total {wall:.2f} s wall")
