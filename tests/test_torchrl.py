"""TorchRL's PettingZooWrapper over the raw and the shielded env (the optional ``torchrl``
extra, installed by ``make test``, so CI runs this): specs, rollouts, both groupings.

TorchRL builds the info spec from the *reset* infos and stores every value as float32, so the
shield's figures must be flat numbers present from reset on (``shield_*``, status as a code).
"""

import numpy as np
import pytest

pytest.importorskip("torchrl")
torch = pytest.importorskip("torch")

from torchrl.envs import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import mlccst_env  # noqa: E402
from mlccst_env.shield.report import INFO_KEYS, NO_STATUS, STATUSES  # noqa: E402
from mlccst_env.wrappers import MLCCSTShield  # noqa: E402

N, CYCLES, STEPS = 8, 20, 25
# torchrl 0.15 notes it was tested with pettingzoo 1.24.3 (we run 1.28): harmless
pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")


def make(shielded: bool, grouping: str):
    par = mlccst_env.parallel_env(num_robots=N, max_cycles=CYCLES)
    group_map = par.subgroup_map() if grouping == "subgroup" else None  # None: one "robot" group
    pz = MLCCSTShield(par) if shielded else par
    return PettingZooWrapper(env=pz, group_map=group_map, seed=0, return_state=True), pz


@pytest.mark.parametrize("grouping", ["default", "subgroup"])
@pytest.mark.parametrize("shielded", [False, True], ids=["raw", "shielded"])
def test_specs_and_rollout(shielded, grouping):
    env, pz = make(shielded, grouping)
    if grouping == "default":
        assert env.group_map == {"robot": [f"robot_{i}" for i in range(N)]}
    else:
        assert env.group_map == {f"subgroup_{g}": [f"robot_{2 * g}", f"robot_{2 * g + 1}"]
                                 for g in range(4)}
    check_env_specs(env)  # runs a short rollout of its own
    if shielded:
        pz.reset_stats()
    td = env.rollout(STEPS, break_when_any_done=False)  # random actions from the spec
    assert td.batch_size == torch.Size([STEPS]) and td["state"].shape == (STEPS, 6 * N)
    done = td["next", "done"].reshape(STEPS)
    assert done.nonzero().flatten().tolist() == [CYCLES - 1]  # max_cycles, then a reset
    for group, agents in env.group_map.items():
        spec = env.full_action_spec[group, "action"]
        assert torch.all(spec.space.low == -1) and torch.all(spec.space.high == 1)
        assert td[group, "action"].shape == (STEPS, len(agents), 2)
        info = td["next", group, "info"]
        assert info["step"][:, 0].tolist() == [*range(1, CYCLES + 1), *range(1, STEPS - CYCLES + 1)]
        if not shielded:
            assert not any(k.startswith("shield_") for k in info.keys())
            continue
        assert set(INFO_KEYS) <= set(info.keys())
        codes = info["shield_status"]
        assert torch.all((codes >= 0) & (codes < len(STATUSES)))
        reset_codes = td[group, "info", "shield_status"]  # the frames that follow a reset
        assert torch.all(reset_codes[0] == NO_STATUS)
        assert torch.all(reset_codes[CYCLES] == NO_STATUS)
        assert torch.all(info["shield_num_edges"] == N - 1)
    if shielded:
        assert pz.stats.steps == STEPS and pz.stats.collisions == 0
        assert pz.stats.disconnections == 0
        assert np.linalg.norm(pz.last_applied, axis=1).max() <= 0.2 * (1 + 1e-12)
