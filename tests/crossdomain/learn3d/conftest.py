"""Shared fixtures of the learn3d tests."""

from __future__ import annotations

import pytest


@pytest.fixture
def one_torch_thread():
    """Tiny networks on a shared machine: one torch thread (waking a second costs more than a
    64-point block's work; with the machine loaded, two threads made a step 100x slower);
    the previous count is restored afterwards."""
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
