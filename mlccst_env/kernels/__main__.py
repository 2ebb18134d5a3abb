"""``python -m mlccst_env.kernels [filter|all]``: compile / load every kernel, print seconds."""

import sys

from .warmup import warmup

times = warmup(sys.argv[1] if len(sys.argv) > 1 else "all")
print(", ".join(f"{k} {v:.2f} s" for k, v in times.items())
      + f"; total {sum(times.values()):.2f} s")
