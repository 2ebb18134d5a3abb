"""Scripted nominal policies (team-level and SB3-style per-agent call shapes)."""

from .scripted import RandomPolicy, TaskPolicy, ZeroPolicy, saturate

__all__ = ["RandomPolicy", "TaskPolicy", "ZeroPolicy", "saturate"]
