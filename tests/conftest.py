"""Fixtures shared by several test modules."""

from __future__ import annotations

import pytest


@pytest.fixture
def one_torch_thread():
    """torch on one thread for the test (tiny MLPs; bit-reproducible training runs), restored
    afterwards."""
    th = pytest.importorskip("torch")
    old = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(old)
