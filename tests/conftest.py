"""Every test runs torch on one thread, as the teacher and worker processes do (more threads only contend
on a 2-core machine; SAC and a GAN fit were 10-30x slower); a test that fails half-way leaves no worker
processes behind (they would wait for their teacher); and the processes a test starts take Ctrl-C as from
a terminal, even where pytest itself was started in the background."""
import os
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


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """With CPDRL_NO_SKIPS=1 (CI sets it) a skipped test fails the run: there the Slurm, network-namespace
    and TLS tests must run, not skip because a tool is missing."""
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if os.environ.get("CPDRL_NO_SKIPS") == "1" and reporter is not None and reporter.stats.get("skipped"):
        reporter.ensure_newline()
        reporter.write_line(f"CPDRL_NO_SKIPS=1: {len(reporter.stats['skipped'])} tests skipped", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
