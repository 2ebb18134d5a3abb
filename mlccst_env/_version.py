"""The package version: the one source (pyproject.toml reads it, CHANGELOG.md follows it)."""

__version__ = "0.3.0"
