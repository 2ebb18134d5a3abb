"""Train a shared PPO policy with the MLCCST shield in the loop (see docs/training.md).

    python train.py --shield mlccst --num-robots 8 --timesteps 200000 --out runs/ppo
    python train.py --eval runs/ppo/final_model.zip

The same as ``mlccst train ...`` and ``mlccst eval MODEL ...``.
"""

import sys

from mlccst_env.cli.training import train_py_main

if __name__ == "__main__":
    raise SystemExit(train_py_main(sys.argv[1:]))
