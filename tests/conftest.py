"""Fixtures shared by several test modules."""

from __future__ import annotations

import os

import pytest

# The first kernel compile of a process logs one line on stderr (mlccst_env.kernels._notice);
# tests that read their commands' stderr line by line would see it whenever the numba cache
# is cold (a fresh clone, an edited kernel). Off for this process and its subprocesses;
# tests/test_kernels_warmup.py turns it on where it tests it.
os.environ.setdefault("MLCCST_ENV_COMPILE_NOTICE", "0")


@pytest.fixture
def one_torch_thread():
    """torch on one thread for the test (tiny MLPs; bit-reproducible training runs), restored
    afterwards."""
    th = pytest.importorskip("torch")
    old = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(old)
