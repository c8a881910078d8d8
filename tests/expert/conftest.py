"""One torch thread for the expert tests: their tensors are tiny, and on a busy 2-core machine a second OpenMP thread
makes each SAC update wait for a descheduled core (10x slower)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
