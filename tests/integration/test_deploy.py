"""The shipped Zenoh configs of deploy/: they keep multicast off, and the router topology works, also
through a router that is killed and restarted mid-run."""
import csv
import signal
import subprocess
import time
from pathlib import Path

import pytest

from protocol.zenoh_config import build_config
from student_worker.scripted import ScriptedStudent
from tests.service_helpers import (
    client_session,
    cpdrl_command,
    free_endpoint,
    read_log_records,
    stop,
    teacher_process,
    tiny_job,
    wait_until,
    worker_process,
)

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


@pytest.mark.slow
def test_a_run_through_a_router_goes_on_after_the_router_is_killed_and_restarted(tmp_path):
    """A real learning run whose teacher and worker both reach each other through `cpdrl router` only: the
    router SIGKILLed mid-run and started again on its endpoint 3 s later; both sides reconnect by themselves,
    the worker joins again and resends, and the run finishes with every episode applied once, in order, and
    every epoch evaluated once."""
    endpoint = free_endpoint()
    job = tiny_job(tmp_path, methods=["currot"], epochs=3, curriculum={"currot": {"n_update": 10}},
                   network={"config_file": str(DEPLOY / "teacher-via-router.json5"), "connect": [endpoint]})
    run_id = job.runs()[0].run_id
    run_dir = tmp_path / "runs" / run_id
    router = subprocess.Popen(cpdrl_command("router", "--listen", endpoint))
    try:
        with teacher_process(job, None, tmp_path) as teacher:
            worker = worker_process(job, run_id, endpoint, tmp_path)
            wait_until(lambda: (run_dir / "episodes.log").exists() and len(read_log_records(run_dir)) >= 15
                       or worker.poll() is not None, timeout=120, what="15 applied episodes")
            assert worker.poll() is None, "the run ended before the router was killed"
            router.send_signal(signal.SIGKILL)
            router.wait()
            time.sleep(3.0)
            router = subprocess.Popen(cpdrl_command("router", "--listen", endpoint))
            log = tmp_path / f"worker-{run_id}.log"
            assert worker.wait(timeout=240) == 0, log.read_text()[-3000:]
            assert teacher.poll() is None
        records = read_log_records(run_dir)
        assert [r.seq for r in records] == list(range(len(records))) and len({r.worker_id for r in records}) == 1
        assert len({r.context_id for r in records}) == len(records)
        with open(run_dir / "evaluations.csv", newline="") as f:
            assert [int(row["epoch"]) for row in csv.DictReader(f)] == [0, 1, 2]
        assert "the teacher is back" in log.read_text()
    finally:
        stop(router)
