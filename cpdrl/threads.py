"""One compute thread per process, for the teacher, the workers and the in-process trainer alike."""
from __future__ import annotations

from threadpoolctl import threadpool_limits


def one_compute_thread() -> None:
    """torch's pool and the BLAS / OpenMP pools at one thread each. The matrices here are small: on two
    threads SPRL's and VDS's updates ran 2.6-5.9 times slower (docs/PERFORMANCE.md, bench/method_cost.py),
    and a process's threads only contend with the other runs' processes for the cores. Every side sets
    the same, so the service and the in-process trainer compute alike. torch is imported here, not above:
    the router and the pulling worker, which compute nothing, never load it (two CPU-seconds each)."""
    import torch

    torch.set_num_threads(1)
    threadpool_limits(1)
