"""AgileRL's IPPO on the shielded env, through AgileRL's own PettingZoo vector env.

Not run in CI: AgileRL 2.58 pins ``tensordict==0.13.0`` and ``pettingzoo<1.27``, so it cannot
share an environment with the project's ``torchrl`` extra (tensordict 0.15); and it imports
``peft`` without declaring it. docs/ecosystem.md has the install. Checked by hand with
agilerl 2.58.0, peft 0.22.0, torch 2.13.0 (CPU), pettingzoo 1.26.1:

    python docs/examples/agilerl_mlccst.py                  # ~30 s on 2 cores

What it shows: ``AsyncPettingZooVecEnv`` takes ``MLCCSTShield(parallel_env(...))`` as it is
(it reads ``possible_agents``, the spaces and ``metadata``); the robots ``robot_0 ..`` share a
prefix, so IPPO builds one policy shared by all of them (AgileRL's ``<group>_<idx>``
convention); the flat shield infos arrive as arrays over the vector env's copies.
"""

from __future__ import annotations

import numpy as np

NUM_ENVS, NUM_ROBOTS, MAX_CYCLES = 2, 4, 50


def make_env():
    import mlccst_env
    from mlccst_env.wrappers import MLCCSTShield

    return MLCCSTShield(mlccst_env.parallel_env(num_robots=NUM_ROBOTS, max_cycles=MAX_CYCLES))


def main(max_steps: int = 400) -> None:
    from agilerl.algorithms import IPPO  # imports peft (AgileRL 2.58)
    from agilerl.training.train_multi_agent_on_policy import train_multi_agent_on_policy
    from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

    env = AsyncPettingZooVecEnv([make_env for _ in range(NUM_ENVS)])  # one process each
    try:
        agents = env.possible_agents
        obs_spaces = [env.single_observation_space(a) for a in agents]
        act_spaces = [env.single_action_space(a) for a in agents]

        # the shield's figures, one array per key over the copies, from reset on
        _, info = env.reset(seed=0)
        print("reset: shield_status", info["robot_0"]["shield_status"],
              "cost", info["robot_0"]["cost"])
        rng = np.random.default_rng(0)
        for _ in range(5):
            _, _, _, _, info = env.step(
                {a: rng.uniform(-1, 1, (NUM_ENVS, 2)).astype(np.float32) for a in agents})
        print("step 5: shield_status", info["robot_0"]["shield_status"],
              "corrected", info["robot_0"]["shield_corrected"],
              "cost", info["robot_0"]["cost"])

        agent = IPPO(obs_spaces, act_spaces, agent_ids=agents, learn_step=100,
                     batch_size=50, update_epochs=2, device="cpu")
        print("IPPO policies:", list(agent.actors.keys()))  # one shared "robot" policy
        pop, fitnesses = train_multi_agent_on_policy(
            env, env_name="mlccst_los_coordination_v2", algo="IPPO", pop=[agent],
            max_steps=max_steps, evo_steps=200, eval_steps=MAX_CYCLES, eval_loop=1,
            verbose=False)
        print(f"trained {pop[0].steps} env steps (over the copies); fitnesses: {fitnesses}")
    finally:
        env.close()


if __name__ == "__main__":  # AsyncPettingZooVecEnv starts worker processes
    main()
