"""The shipped Zenoh configs of deploy/: they keep multicast off, and the router topology works."""
import subprocess
from pathlib import Path

import pytest

from protocol.zenoh_config import build_config
from student_worker.scripted import ScriptedStudent
from tests.service_helpers import client_session, cpdrl_command, free_endpoint, stop, teacher_process, tiny_job

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
ROLES = {"teacher": "teacher", "worker": "worker", "router": "router", "teacher-via-router": "teacher"}


@pytest.mark.parametrize("name", sorted(ROLES))
def test_shipped_configs_never_scout_by_multicast(name):
    config = build_config(ROLES[name], config_file=str(DEPLOY / f"{name}.json5"), connect=["tcp/127.0.0.1:7447"])
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("transport/shared_memory/enabled") == "false"


@pytest.mark.slow
def test_teacher_and_worker_through_a_router(tmp_path):
    endpoint = free_endpoint()
    router = subprocess.Popen(cpdrl_command("router", "--listen", endpoint))
    try:
        job = tiny_job(tmp_path, methods=["sequence"],
                       network={"config_file": str(DEPLOY / "teacher-via-router.json5"), "connect": [endpoint]})
        with teacher_process(job, None, tmp_path), client_session(endpoint) as session:
            run_id = job.runs()[0].run_id
            student = ScriptedStudent(session, job.namespace, [run_id], job.preset, "via-router")
            student.join()
            student.serve(30)
            student.close()
        assert [i for i, _ in student.received[run_id]] == list(range(30))
    finally:
        stop(router)
