"""mlccst_env: multi-robot LOS connectivity environment and the MLCCST safety filter."""

__version__ = "0.1.0"
