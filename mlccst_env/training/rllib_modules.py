"""The RLlib backend's networks: SB3's initialisation of RLlib's PPO modules and their export
as plain torch (:func:`export_policy`, loaded without ray by :class:`~.policy.ExportedPolicy`)."""

from __future__ import annotations

import math
from pathlib import Path

from ..experiments.records import write_json
from .config import TrainConfig
from .policy import EXPORT_FORMAT, EXPORT_SPEC, EXPORT_WEIGHTS

__all__ = ["actor_weights", "export_policy", "init_modules"]


def init_modules(learner, modules: list[str], log_std_init: float, residual: bool,
                  seed: int) -> None:
    """SB3's initialisation of each module on the learner (module docstring)."""
    import torch

    torch.manual_seed(seed)
    for mid in modules:
        mod = learner.module[mid]
        enc = mod.encoder
        for part in (getattr(enc, "actor_encoder", enc), getattr(enc, "critic_encoder", None)):
            for layer in _linears(part):
                torch.nn.init.orthogonal_(layer.weight, gain=math.sqrt(2))
                torch.nn.init.zeros_(layer.bias)
        for head, gain in ((mod.pi, 0.01), (mod.vf, 1.0)):
            layers = _linears(head)
            for k, layer in enumerate(layers):
                torch.nn.init.orthogonal_(layer.weight,
                                          gain=gain if k == len(layers) - 1 else math.sqrt(2))
                torch.nn.init.zeros_(layer.bias)
        with torch.no_grad():
            mod.pi.log_std.fill_(log_std_init)
            if residual:
                _linears(mod.pi)[-1].weight.zero_()


def _linears(net) -> list:
    import torch

    return [] if net is None else [m for m in net.modules() if isinstance(m, torch.nn.Linear)]


def actor_weights(learner, modules: list[str]) -> dict:
    """Per module: the policy MLP's layers ``[(W, b), ...]`` and ``log_std`` (numpy)."""
    out = {}
    for mid in modules:
        mod = learner.module[mid]
        enc = getattr(mod.encoder, "actor_encoder", mod.encoder)
        layers = _linears(enc) + _linears(mod.pi)
        out[mid] = {"layers": [(lay.weight.detach().cpu().numpy().copy(),
                                lay.bias.detach().cpu().numpy().copy()) for lay in layers],
                    "log_std": mod.pi.log_std.detach().cpu().numpy().copy()}
    return out


def export_policy(weights: dict, out: Path, config: TrainConfig, obs_dim: int,
                  action_dim: int, route: dict | None, source: dict) -> Path:
    """Write ``policy.json`` and the module files (``policy.pt``, or ``policy_<module>.pt``
    per subgroup) for :class:`~.policy.ExportedPolicy`; returns the JSON's path."""
    import torch

    files = {}
    for mid, w in weights.items():
        state = {}
        for k, (weight, bias) in enumerate(w["layers"]):
            state[f"{2 * k}.weight"] = torch.as_tensor(weight)
            state[f"{2 * k}.bias"] = torch.as_tensor(bias)
        state["log_std"] = torch.as_tensor(w["log_std"])
        name = EXPORT_WEIGHTS if len(weights) == 1 else f"policy_{mid}.pt"
        torch.save(state, out / name)
        files[mid] = name
    spec = {"format": EXPORT_FORMAT, "version": 1, "obs_dim": int(obs_dim),
            "hidden_sizes": list(config.net_arch), "activation": "tanh",
            "action_dim": int(action_dim), "action_low": -1.0, "action_high": 1.0,
            "deterministic": "mean", "distribution": "diagonal Gaussian, state-independent "
            "log_std", "residual": bool(config.residual), "modules": files, "route": route,
            "source": source}
    return write_json(out / EXPORT_SPEC, spec)
