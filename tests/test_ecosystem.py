"""What docs/ecosystem.md claims that the main venv can check: TorchRL's ``Collector`` over
the shielded env (random and a tiny MLP policy), the shielded AEC env
(``parallel_to_aec(MLCCSTShield(par))``: PettingZoo's ``api_test``, a rollout with the shield
infos, TorchRL's ``PettingZooWrapper(use_mask=True)``), and the safe-RL ``cost`` convention
(per robot raw and shielded, the centralised view's team sum).

BenchMARL, AgileRL and RLlib each need their own venv and are checked by hand (the page says
with which versions).
"""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.utils.conversions import parallel_to_aec

import mlccst_env
from mlccst_env.shield.report import INFO_KEYS, NO_STATUS, STATUSES
from mlccst_env.wrappers import MLCCSTShield

N = 8
# torchrl 0.15 notes it was tested with pettingzoo 1.24.3 (we run 1.28): harmless
pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")


def shielded(num_robots=N, max_cycles=20):
    return MLCCSTShield(mlccst_env.parallel_env(num_robots=num_robots, max_cycles=max_cycles))


# ------------------------------------------------------------------------- TorchRL collector
def _torchrl():
    pytest.importorskip("torchrl")
    torch = pytest.importorskip("torch")
    from torchrl.envs import PettingZooWrapper

    return torch, PettingZooWrapper


def test_collector_random_policy_collects_shield_infos():
    torch, PettingZooWrapper = _torchrl()
    from torchrl.collectors import Collector  # torchrl 0.15's name (no SyncDataCollector)

    pz = shielded(max_cycles=20)
    env = PettingZooWrapper(env=pz, return_state=True, seed=0)
    collector = Collector(env, policy=None, frames_per_batch=25, total_frames=50)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and all(b.batch_size == torch.Size([25]) for b in batches)
    td = torch.cat(batches)
    info = td["next", "robot", "info"]
    assert set(INFO_KEYS) | {"cost"} <= set(info.keys())
    assert info["shield_status"].shape == (50, N)
    assert torch.all((info["shield_status"] >= 0) & (info["shield_status"] < len(STATUSES)))
    # behind the shield the cost is the correction indicator
    assert torch.equal(info["cost"], info["shield_corrected"])
    # a reset every max_cycles: the first frame and the one after the time limit hold -1
    reset_codes = td["robot", "info", "shield_status"]
    assert torch.all(reset_codes[0] == NO_STATUS) and torch.all(reset_codes[20] == NO_STATUS)
    assert td["next", "done"].reshape(-1).nonzero().flatten().tolist() == [19, 39]
    assert pz.stats.collisions == 0 and pz.stats.disconnections == 0


@pytest.mark.parametrize("grouping", ["default", "subgroup"])
def test_collector_tiny_mlp_policy_per_group(grouping):
    torch, PettingZooWrapper = _torchrl()
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torch import nn
    from torchrl.collectors import Collector

    par = mlccst_env.parallel_env(num_robots=N, max_cycles=20)
    group_map = par.subgroup_map() if grouping == "subgroup" else None
    env = PettingZooWrapper(env=MLCCSTShield(par), group_map=group_map, seed=0)
    torch.manual_seed(0)
    obs_dim = env.observation_spec["robot" if group_map is None else "subgroup_0",
                                   "observation"].shape[-1]
    # one module per group: one group = one shared policy, four groups = four policies
    policies = {g: TensorDictModule(nn.Sequential(nn.Linear(obs_dim, 16), nn.Tanh(),
                                                  nn.Linear(16, 2), nn.Tanh()),
                                    in_keys=[(g, "observation")], out_keys=[(g, "action")])
                for g in env.group_map}
    policy = TensorDictSequential(*policies.values())
    collector = Collector(env, policy, frames_per_batch=20, total_frames=20,
                          auto_register_policy_transforms=False)  # 0.15 warns otherwise
    td = next(iter(collector))
    collector.shutdown()
    assert len(policies) == (1 if grouping == "default" else 4)
    for g, agents in env.group_map.items():
        action = td[g, "action"]
        assert action.shape == (20, len(agents), 2) and action.abs().max() <= 1
        assert td["next", g, "info", "shield_num_edges"].min() == N - 1


# ------------------------------------------------------------------------------ AEC shield
def test_shielded_aec_passes_pettingzoo_api_test():
    from pettingzoo.test import api_test

    api_test(parallel_to_aec(shielded(num_robots=4, max_cycles=30)), num_cycles=40)


def test_shielded_aec_rollout_has_shield_infos():
    pz = shielded(max_cycles=10)
    aec = parallel_to_aec(pz)
    aec.reset(seed=0)
    assert all(aec.infos[a]["shield_status"] == NO_STATUS for a in aec.agents)
    rng = np.random.default_rng(0)
    turns = 0
    for _ in aec.agent_iter():
        _, _, term, trunc, info = aec.last()
        assert set(INFO_KEYS) | {"cost"} <= set(info)
        if term or trunc:
            aec.step(None)
            continue
        aec.step(rng.uniform(-1, 1, 2).astype(np.float32))
        turns += 1
        if turns % N == 0:  # the whole team has acted: one filtered joint step
            assert pz.stats.steps == turns // N
            assert all(0 <= aec.infos[a]["shield_status"] < len(STATUSES) for a in aec.agents)
            assert all(aec.infos[a]["cost"] == float(aec.infos[a]["shield_corrected"])
                       for a in aec.agents)
    assert turns == 10 * N and pz.stats.steps == 10
    assert pz.stats.collisions == 0 and pz.stats.disconnections == 0


def test_torchrl_aec_use_mask():
    torch, PettingZooWrapper = _torchrl()
    from torchrl.envs.utils import check_env_specs

    pz = shielded(max_cycles=5)
    env = PettingZooWrapper(env=parallel_to_aec(pz), use_mask=True, seed=0)
    # an AEC env gets one group per agent by default
    assert env.group_map == {f"robot_{i}": [f"robot_{i}"] for i in range(N)}
    check_env_specs(env)
    pz.reset_stats()
    frames = 5 * N + 3  # through the max_cycles reset
    td = env.rollout(frames, break_when_any_done=False)
    mask = torch.stack([td["next", f"robot_{i}", "mask"].reshape(frames) for i in range(N)], 1)
    assert torch.all(mask.sum(1) == 1)  # one robot to act next
    turn = mask.int().argmax(1)
    assert turn[: 2 * N].tolist() == [(t + 1) % N for t in range(2 * N)]
    status = torch.stack([td["next", f"robot_{i}", "info", "shield_status"].reshape(frames)
                          for i in range(N)], 1)
    assert torch.all(status[: N - 1] == NO_STATUS)  # no joint step yet
    assert torch.all((status[N - 1: 5 * N - 1] >= 0) & (status[N - 1: 5 * N - 1] < len(STATUSES)))
    done = td["next", "done"].reshape(frames).nonzero().flatten().tolist()
    assert done == [5 * N - 1]
    assert pz.stats.steps == 5 and pz.stats.collisions == 0 and pz.stats.disconnections == 0


# ------------------------------------------------------------------------------ safe-RL cost
def _outward(env, speed=1.0):
    """Every robot straight away from the team's centroid: disconnects the raw team."""
    x = env.unwrapped.world.positions
    d = x - x.mean(axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    return {a: (speed * d[i]).astype(np.float32) for i, a in enumerate(env.possible_agents)}


def test_cost_raw_counts_disconnections_shielded_counts_corrections():
    raw = mlccst_env.parallel_env(num_robots=N, max_cycles=40)
    _, infos = raw.reset(seed=0)
    assert all(i["cost"] == 0.0 for i in infos.values())
    raw_costs = []
    for _ in range(40):
        _, _, _, _, infos = raw.step(_outward(raw))
        for i in infos.values():
            broken = (not i["connected"]) + (not i["subgroup_connected"])
            hit = i["min_robot_distance"] < raw.unwrapped.limits.r_safe
            assert i["cost"] >= (1.0 if broken or hit else 0.0)
            raw_costs.append(i["cost"])
    assert max(raw_costs) >= 1.0  # the team came apart

    sh = shielded(max_cycles=40)
    _, infos = sh.reset(seed=0)
    assert all(i["cost"] == 0.0 for i in infos.values())
    corrected = 0
    for _ in range(40):
        _, _, _, _, infos = sh.step(_outward(sh))
        for i in infos.values():
            assert i["cost"] == float(i["shield_corrected"])
            corrected += i["shield_corrected"]
    assert corrected > 0 and sh.stats.disconnections == 0 and sh.stats.collisions == 0


def test_centralised_view_cost_is_the_team_sum():
    import gymnasium as gym

    gym_env = gym.make("mlccst_env/LOSCoordination-v2", num_robots=N, max_cycles=30,
                       shield="mlccst")
    par = shielded(max_cycles=30)
    _, info = gym_env.reset(seed=3)
    _, infos = par.reset(seed=3)
    assert info["cost"] == 0.0
    rng = np.random.default_rng(0)
    total = 0.0
    for _ in range(30):
        a = rng.uniform(-1, 1, (N, 2)).astype(np.float32)
        _, _, _, _, info = gym_env.step(a.ravel())
        _, _, _, _, infos = par.step({g: a[i] for i, g in enumerate(par.possible_agents)})
        team = sum(i["cost"] for i in infos.values())
        assert info["cost"] == pytest.approx(team)
        assert info["shield_num_corrected"] == sum(i["shield_corrected"] for i in infos.values())
        total += team
    assert total > 0  # random commands get corrected now and then
