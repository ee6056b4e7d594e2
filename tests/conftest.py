"""Every test runs torch on one thread, as the teacher and worker processes do (STACK.md: more threads
only contend on a 2-core machine; SAC and a GAN fit were 10-30x slower); and a test that fails
half-way leaves no worker processes behind (they would wait for their teacher)."""
import pytest
import torch

from tests.service_helpers import SPAWNED, stop


@pytest.fixture(autouse=True)
def stop_leftover_workers():
    yield
    while SPAWNED:
        stop(SPAWNED.pop(), timeout=10.0)


@pytest.fixture(autouse=True)
def one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
