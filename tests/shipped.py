"""What every shipped model (``models/*``) must do under its shield: the check the model
tests share."""

from __future__ import annotations


def drive_safely(env, policy, seed: int = 123, steps: int = 150) -> None:
    """Drive ``env`` (a shielded env from ``load_trained``) with ``policy`` for ``steps``
    steps from ``seed``: never a collision, an LOS disconnection or a fallback, and the
    team's task distance falls below 0.8 of its start."""
    obs, _ = env.reset(seed=seed)
    world = env.unwrapped.world
    start = world.task_distance()
    limits = env.unwrapped.limits
    for _ in range(steps):
        obs, _, _, _, _ = env.step(policy.predict(obs)[0])
        c = world.connectivity()
        assert c.connected and all(c.subgroup_connected)
        assert c.min_robot_distance >= limits.r_safe - 1e-9
        assert c.min_obstacle_distance >= limits.r_obs - 1e-9
    assert env.stats.fallbacks == 0 and env.stats.collisions == 0
    assert world.task_distance() < 0.8 * start
