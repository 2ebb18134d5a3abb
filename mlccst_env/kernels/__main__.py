"""``python -m mlccst_env.kernels [filter|all]``: compile / load every kernel, print seconds."""

import sys
import time

t0 = time.perf_counter()
from .warmup import warmup  # noqa: E402  (the import itself is part of the cost)

t_import = time.perf_counter() - t0
times = warmup(sys.argv[1] if len(sys.argv) > 1 else "all")
print(f"import {t_import:.2f} s; " + ", ".join(f"{k} {v:.2f} s" for k, v in times.items())
      + f"; total {t_import + sum(times.values()):.2f} s")
