"""Train a shared PPO policy with the MLCCST shield in the loop (see docs/training.md).

    python train.py --shield mlccst --num-robots 8 --timesteps 200000 --out runs/ppo
    python train.py --eval runs/ppo/final_model.zip
"""

from mlccst_env.training.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
