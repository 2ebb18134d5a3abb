"""A BenchMARL task for mlccst_env (shielded or not), run with MAPPO for a few iterations.

Not run in CI: BenchMARL 1.5.2 pins torchrl<0.12, which cannot share an environment with the
torchrl 0.15 of the `torchrl` extra (docs/ecosystem.md has the separate install). Checked by
hand with benchmarl 1.5.2, torchrl 0.11.1, torch 2.13.0 (CPU):

    python -m mlccst_env.kernels                        # once: compile the numba kernels
    python docs/examples/benchmarl_mlccst.py            # 10-30 s on 2 cores (~65 s more
                                                        # if the kernels are not compiled)

The env needs no adapter: it takes BenchMARL's `max_cycles` key, and the shield's infos are
flat numbers from reset on, so TorchRL's PettingZooWrapper specs them (BenchMARL logs every
one as collection/<group>/info/<key>).
"""

from __future__ import annotations

from collections.abc import Callable

from benchmarl.algorithms import MappoConfig
from benchmarl.environments import Task
from benchmarl.environments.pettingzoo.common import PettingZooClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torchrl.envs import EnvBase, PettingZooWrapper

#: the task config (the same keys as docs/examples/los_coordination.yaml)
CONFIG = {"max_cycles": 50, "num_robots": 8, "scenario": "paper", "shield": "mlccst"}


def make_pettingzoo_env(max_cycles: int, num_robots: int, scenario: str, shield: str | None):
    import mlccst_env
    from mlccst_env.wrappers import MLCCSTShield

    par = mlccst_env.parallel_env(scenario=scenario, num_robots=num_robots,
                                  max_cycles=max_cycles)
    return par if shield is None else MLCCSTShield(par, method=shield)


class LOSTaskFlags:
    """What the task is, whatever the env route (also used by benchmarl_batched.py)."""

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:  # env.state(): a centralised critic for MAPPO
        return True

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:  # the evaluation rollout length
        return self.config["max_cycles"]

    @staticmethod
    def env_name() -> str:
        return "mlccst"


class LOSCoordinationClass(LOSTaskFlags, PettingZooClass):
    """PettingZooClass already derives the observation/info/state/action specs from the
    wrapped env; only the env factory and the flags differ."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device) -> Callable[[], EnvBase]:
        config = dict(self.config)
        return lambda: PettingZooWrapper(env=make_pettingzoo_env(**config), seed=seed,
                                         device=device, return_state=True)


class LOSCoordinationTask(Task):
    LOS_COORDINATION = None

    @staticmethod
    def associated_class():
        return LOSCoordinationClass


def main(out: str = "runs/benchmarl_mlccst") -> None:
    task = LOSCoordinationTask.LOS_COORDINATION.get_task(config=dict(CONFIG))
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_iters, cfg.max_n_frames = 3, None
    cfg.on_policy_collected_frames_per_batch = 200
    cfg.on_policy_n_envs_per_worker = 2
    cfg.on_policy_n_minibatch_iters = 2
    cfg.on_policy_minibatch_size = 100
    cfg.evaluation_interval, cfg.evaluation_episodes, cfg.render = 400, 1, False
    cfg.loggers, cfg.save_folder = ["csv"], out
    import os

    os.makedirs(out, exist_ok=True)
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg).run()


if __name__ == "__main__":
    main()
