"""models/mappo_escape_n8: the shipped learned policy of issue 32 (MAPPO, a residual over the
escape controller) rebuilds the env it trained in and drives it safely."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

from shipped import drive_safely  # noqa: E402

from mlccst_env.training import TrainConfig, load_trained  # noqa: E402

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "mappo_escape_n8"


@pytest.mark.parametrize("n", [8, 16])
def test_the_shipped_finisher_rebuilds_its_env_and_is_safe(n):
    """Its env options (the escape controller behind the residual, the holds, the episode
    blocks) come back from train_summary.json; under the shield on a seed it never trained
    on, at N = 8 and 16: no collision, no LOS disconnection, no fallback, and the team's
    task distance falls."""
    policy, env = load_trained(SHIPPED, num_robots=n)
    config = TrainConfig.from_dict(json.loads((SHIPPED / "train_summary.json").read_text())
                                   ["config"])
    assert policy.env_options == config.env_options()
    base = env.unwrapped
    assert base.nominal == "escape" and base.hold_in_region and base.hold_fade == 0.1
    assert base.obs_layout.progress_clock and base.obs_layout.scripted
    drive_safely(env, policy)


def test_the_shipped_finisher_is_small_and_documented():
    files = {p.name for p in SHIPPED.iterdir()}
    assert {"policy.json", "policy.pt", "train_summary.json", "README.md"} <= files
    shipped = [p for p in SHIPPED.rglob("*") if p.is_file()
               and not p.relative_to(SHIPPED).parts[0].startswith("eval")]
    assert sum(p.stat().st_size for p in shipped) < 1_000_000
    assert "mlccst train --backend torchrl" in (SHIPPED / "README.md").read_text()
