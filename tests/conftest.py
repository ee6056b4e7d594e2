"""A test that fails half-way leaves no worker processes behind (they would wait for their teacher)."""
import pytest

from tests.service_helpers import SPAWNED, stop


@pytest.fixture(autouse=True)
def stop_leftover_workers():
    yield
    while SPAWNED:
        stop(SPAWNED.pop(), timeout=10.0)
