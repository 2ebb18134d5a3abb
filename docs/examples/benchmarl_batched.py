"""A BenchMARL task on the batched TorchRL env (mlccst_env.torchrl.LOSCoordinationEnv), run
with MAPPO for a few iterations.

The same task as docs/examples/benchmarl_mlccst.py (same config keys, the mapping in
docs/examples/los_coordination.yaml), but the env factory returns one
``LOSCoordinationEnv(num_envs=...)`` holding all copies, the way BenchMARL's VMAS task does,
instead of a PettingZooWrapper that BenchMARL stacks in a SerialEnv. BenchMARL passes
``num_envs`` = ``on_policy_n_envs_per_worker`` for collection and ``evaluation_episodes`` for
the test env; an env with a non-empty batch size is used as it is.

Not run in CI: BenchMARL 1.5.2 pins torchrl<0.12 (docs/ecosystem.md has the separate install).
Checked by hand with benchmarl 1.5.2, torchrl 0.11.1, tensordict 0.11.0, torch 2.13.0 (CPU):

    python -m mlccst_env.kernels                        # once: compile the numba kernels
    python docs/examples/benchmarl_batched.py

docs/examples/benchmarl_speed.py compares its collection speed with benchmarl_mlccst.py's. On a
busy 2-core machine ``torch.set_num_threads(1)`` (before torchrl is imported, or set
``torchrl._THREAD_POOL_INIT`` too: SerialEnv.close() restores that count) made collection
about 4x faster here: the policy's small MLP ran slower on 2 contended threads than on 1.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

from benchmarl.algorithms import MappoConfig
from benchmarl.environments import Task, TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig

# CONFIG: the same task config (``group_map`` "robot" | "subgroup" may be added: a keyword of
# LOSCoordinationEnv); LOSTaskFlags: the task's flags (continuous actions, state, max_steps)
from benchmarl_mlccst import CONFIG, LOSTaskFlags  # noqa: E402  (the sibling script)
from torchrl.data import Composite
from torchrl.envs import EnvBase


def make_batched_env(num_envs: int, seed: int | None, device, **config) -> EnvBase:
    from mlccst_env.torchrl import LOSCoordinationEnv

    env = LOSCoordinationEnv(num_envs=num_envs, return_state=True, device=device, **config)
    if seed is not None:
        env.set_seed(seed)  # copy b starts from seed + b
    return env


class LOSCoordinationBatchedClass(LOSTaskFlags, TaskClass):
    """Specs as in BenchMARL's VmasClass: the env's unbatched specs, split into observation,
    info and state."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device) -> Callable[[], EnvBase]:
        config = copy.deepcopy(dict(self.config))
        return lambda: make_batched_env(num_envs, seed, device, **config)

    def group_map(self, env) -> dict[str, list[str]]:
        # the env's group_map holds robot indices; BenchMARL wants agent names
        env = env.base_env if hasattr(env, "base_env") else env
        names = env.copies[0].possible_agents
        return {group: [names[i] for i in members] for group, members in env.group_map.items()}

    def observation_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        for group in self.group_map(env):
            del spec[(group, "info")]
        del spec["state"]
        return spec

    def info_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        for group in self.group_map(env):
            del spec[(group, "observation")]
        del spec["state"]
        return spec

    def state_spec(self, env) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env) -> None:
        return None


class LOSCoordinationBatchedTask(Task):
    LOS_COORDINATION = None

    @staticmethod
    def associated_class():
        return LOSCoordinationBatchedClass


def experiment_config(out: str, frames: int = 2048, num_envs: int = 32, iters: int = 3,
                      evaluation: bool = True) -> ExperimentConfig:
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_iters, cfg.max_n_frames = iters, None
    cfg.on_policy_collected_frames_per_batch = frames
    cfg.on_policy_n_envs_per_worker = num_envs  # the batch size B of the env
    cfg.on_policy_n_minibatch_iters = 2
    cfg.on_policy_minibatch_size = 512
    cfg.evaluation = evaluation
    cfg.evaluation_interval, cfg.evaluation_episodes, cfg.render = 10 * frames, 4, False
    cfg.loggers, cfg.save_folder = ["csv"], out
    return cfg


def main(out: str = "runs/benchmarl_batched") -> None:
    import os

    os.makedirs(out, exist_ok=True)
    task = LOSCoordinationBatchedTask.LOS_COORDINATION.get_task(config=dict(CONFIG))
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0,
               config=experiment_config(out)).run()


if __name__ == "__main__":
    main()
