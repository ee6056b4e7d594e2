"""The two halves as process entry points: a teacher serving a job's runs, a worker serving one run."""
from __future__ import annotations

import json
import logging
import signal
import threading
from pathlib import Path

from cpdrl.config import JobConfig
from cpdrl.threads import one_compute_thread
from protocol.runspec import RunSpec
from protocol.zenoh_config import build_config, open_session


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def serve_teacher(
    job: JobConfig, specs: list[RunSpec], listen: list[str], connect: list[str] | None = None,
    config_file: str | None = None, lease_ms: int | None = None, resume: bool = False,
) -> None:
    """Run until SIGINT/SIGTERM; every run's state is checkpointed on the way out. With `resume`, each
    run continues from its checkpoint and episode log in the job's out directory."""
    from teacher_service.service import TeacherService

    one_compute_thread()
    config = build_config(
        "teacher", listen=listen or job.network.listen, connect=connect or job.network.connect,
        config_file=config_file or job.network.config_file or None, lease_ms=lease_ms,
    )
    session = open_session(config)
    stop = _stop_on_signals()
    out = Path(job.out)
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        (out / "job.json").write_text(json.dumps(job.to_dict(), indent=2, sort_keys=True))
    service = TeacherService(specs, job.namespace, out, session, resume=resume)
    logging.getLogger("cpdrl.teacher").info("teacher serving %d runs on %s", len(specs), listen or job.network.listen)
    try:
        service.serve(stop)
    finally:
        session.close()


def serve_worker(
    namespace: str, run_id: str, preset: str, connect: list[str], out: str, config_file: str | None = None,
    lease_ms: int | None = None, worker_id: str | None = None,
) -> None:
    from student_worker.worker import StudentWorker

    one_compute_thread()
    session = open_session(build_config("worker", connect=connect, config_file=config_file, lease_ms=lease_ms))
    worker = StudentWorker(session, namespace, run_id, preset, Path(out), worker_id=worker_id)
    try:
        worker.run()
    finally:
        worker.close()
        session.close()


def serve_router(listen: list[str], config_file: str | None = None) -> None:
    """A Zenoh router in a Python session (no zenohd package exists here: STACK.md), until a signal."""
    session = open_session(build_config("router", listen=listen, config_file=config_file))
    stop = _stop_on_signals()
    try:
        stop.wait()
    finally:
        session.close()
