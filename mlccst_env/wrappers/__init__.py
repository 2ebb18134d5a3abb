"""Wrappers over the environment; one per file."""

from .shield import MLCCSTShield, ShieldStats

__all__ = ["MLCCSTShield", "ShieldStats"]
