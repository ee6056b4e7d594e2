"""Every test runs torch on one thread, as the teacher and worker processes do (more threads only contend
on a 2-core machine; SAC and a GAN fit were 10-30x slower); a test that fails half-way leaves no worker
processes behind (they would wait for their teacher); and the processes a test starts take Ctrl-C as from
a terminal, even where pytest itself was started in the background."""
import signal

import pytest
import torch

from tests.service_helpers import SPAWNED, stop


def pytest_configure(config: pytest.Config) -> None:
    """A shell starts a background command (`nohup ... &`, a script's `&`) with SIGINT ignored, and the
    processes it starts inherit that: a worker would not stop on the Ctrl-C a test sends it. A Python
    handler is not inherited across exec, so with it back the tests' processes start with the default."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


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

