"""RL training with the shield in the loop: PPO, one policy shared by all robots.

``python train.py --help`` is the command line; from Python::

    from mlccst_env.training import TrainConfig, train, load_trained
    result = train(TrainConfig(num_robots=8, timesteps=200_000), out_dir="runs/ppo")
    policy, env = load_trained("runs/ppo")

stable-baselines3, torch and supersuit are the ``train`` extra; they are imported when a
function needs them (:class:`TrainConfig` works without them).
"""

from __future__ import annotations

from .config import LEARN_FROM, TrainConfig
from .seeds import SELECTION_SEEDS, TEST_SEEDS

__all__ = ["LEARN_FROM", "SELECTION_SEEDS", "TEST_SEEDS", "ExportedPolicy", "TrainConfig",
           "TrainResult", "TrainedPolicy", "evaluate", "load_summary", "load_trained",
           "make_parallel_env", "make_vec_env", "train"]

_LAZY = {
    "train": "ppo", "TrainResult": "ppo", "TrainedPolicy": "policy", "load_trained": "policy",
    "ExportedPolicy": "policy",
    "load_summary": "policy", "make_vec_env": "adapter", "make_parallel_env": "adapter",
    "evaluate": "evaluate",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        module = importlib.import_module(f".{_LAZY[name]}", __name__)
        # ``evaluate`` is the module, callable as its function (whichever import came first,
        # Python binds the submodule to this name)
        return module if name == "evaluate" else getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
