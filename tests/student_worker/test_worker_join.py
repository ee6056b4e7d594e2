"""A worker refuses, with a message naming the cause, a teacher it cannot serve."""
from pathlib import Path

import pytest

from protocol.codec import decode, encode
from protocol.keys import RunKeys
from protocol.messages import PROTOCOL_VERSION, Welcome, to_bytes
from protocol.zenoh_config import build_config, open_session
from student_worker.worker import StudentWorker, WorkerRefused
from tests.service_helpers import free_endpoint, teacher_process, tiny_job


def test_a_teacher_speaking_another_protocol_version_is_refused(tmp_path):
    endpoint = free_endpoint()
    teacher = open_session(build_config("teacher", listen=[endpoint]))
    worker_session = open_session(build_config("worker", connect=[endpoint]))
    try:
        welcome = decode(to_bytes(Welcome("pm-1", "", "", {}, -1)), 10**6)
        future = encode({**welcome, "version": PROTOCOL_VERSION + 1})

        def answer(query) -> None:
            with query:
                query.reply(query.key_expr, future)

        queryable = teacher.declare_queryable(RunKeys("ns", "pm-1").hello, answer)
        worker = StudentWorker(worker_session, "ns", "pm-1", "point_mass", Path(tmp_path), join_timeout_s=10)
        with pytest.raises(WorkerRefused,
                           match=f"version {PROTOCOL_VERSION + 1}.*version {PROTOCOL_VERSION}") as refused:
            worker.join()
        assert refused.value.refusal == "protocol_version"
        worker.close()
        queryable.undeclare()
    finally:
        worker_session.close()
        teacher.close()


@pytest.mark.slow
def test_a_run_of_another_preset_is_refused_by_the_teacher(tmp_path):
    job = tiny_job(tmp_path, methods=["currot"])
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path):
        session = open_session(build_config("worker", connect=[endpoint]))
        try:
            worker = StudentWorker(session, job.namespace, job.runs()[0].run_id, "stump_tracks_trivial",
                                   Path(tmp_path), join_timeout_s=30)
            with pytest.raises(WorkerRefused, match="uses preset 'point_mass'") as refused:
                worker.join()
            assert refused.value.refusal == "wrong_preset"
            worker.close()
        finally:
            session.close()
