"""Register the Gymnasium ids without importing Gymnasium at ``import mlccst_env``.

``import mlccst_env`` must stay light (``mlccst_env.shield`` is used on robots, without any RL
framework), yet ``gymnasium.make("mlccst_env/...")`` must work after it. If Gymnasium is
already imported, the ids are registered at once; otherwise a one-shot import hook registers
them right after Gymnasium's own ``__init__`` has run, whenever that happens.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys

__all__ = ["install"]


def _register() -> None:
    from .envs.registration import register_envs

    register_envs()


class _AfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds ``gymnasium`` like the normal path finder, and registers once it has loaded."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "gymnasium":
            return None
        _remove()
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return spec
        loader = spec.loader
        exec_module = loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            _register()

        loader.exec_module = exec_then_register  # type: ignore[method-assign]
        return spec


_HOOK = _AfterGymnasium()


def _remove() -> None:
    if _HOOK in sys.meta_path:
        sys.meta_path.remove(_HOOK)


def install() -> None:
    """Register now if Gymnasium is loaded, else when it is first imported."""
    if "gymnasium" in sys.modules:
        _register()
    elif _HOOK not in sys.meta_path:
        sys.meta_path.insert(0, _HOOK)
