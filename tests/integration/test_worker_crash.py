"""Workers killed at random moments and a teacher frozen past its lease: nothing is lost or applied twice."""
import json
import random
import signal
import time

import pytest

from tests.service_helpers import free_endpoint, read_log_records, teacher_process, tiny_job, wait_until, worker_process

pytestmark = pytest.mark.slow


def check_exactly_once(run_dir) -> list:
    records = read_log_records(run_dir)
    assert [r.seq for r in records] == list(range(len(records)))  # none lost, none twice, in order
    assert len({r.context_id for r in records}) == len(records)
    summary = json.loads(next((run_dir / "student").glob("summary-*.json")).read_text())
    assert summary["episodes_sent"] == len(records) and summary["unacked"] == []
    return records


def test_a_worker_killed_ten_times_loses_nothing(tmp_path):
    job = tiny_job(tmp_path, methods=["currot"], epochs=5, curriculum={"currot": {"n_update": 10}})
    spec = job.runs()[0]
    run_dir = tmp_path / "runs" / spec.run_id
    endpoint = free_endpoint()
    rng = random.Random(0)
    kills = 0
    with teacher_process(job, endpoint, tmp_path) as teacher:
        worker = worker_process(job, spec.run_id, endpoint, tmp_path)
        while kills < 10:
            time.sleep(rng.uniform(3.0, 7.0))  # a worker needs ~3 s to start: kill it at any point after
            if worker.poll() is not None:
                break
            worker.send_signal(signal.SIGKILL)
            worker.wait()
            kills += 1
            worker = worker_process(job, spec.run_id, endpoint, tmp_path)
        assert worker.wait(timeout=300) == 0, (tmp_path / f"worker-{spec.run_id}.log").read_text()[-3000:]
        assert teacher.poll() is None
    assert kills == 10
    records = check_exactly_once(run_dir)
    assert len(records) > 0
    assert "resumed the learner" in (tmp_path / f"worker-{spec.run_id}.log").read_text()


def test_a_teacher_frozen_past_its_lease_loses_nothing(tmp_path):
    job = tiny_job(tmp_path, methods=["currot"], epochs=3, curriculum={"currot": {"n_update": 10}})
    spec = job.runs()[0]
    run_dir = tmp_path / "runs" / spec.run_id
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path, lease_ms=2000) as teacher:
        worker = worker_process(job, spec.run_id, endpoint, tmp_path, lease_ms=2000)
        wait_until(lambda: (run_dir / "trace.csv").exists() and len((run_dir / "trace.csv").read_text().splitlines()) > 10,
                   timeout=120, what="episodes before the stall")
        teacher.send_signal(signal.SIGSTOP)
        time.sleep(6.0)  # three leases
        teacher.send_signal(signal.SIGCONT)
        assert worker.wait(timeout=240) == 0, (tmp_path / f"worker-{spec.run_id}.log").read_text()[-3000:]
        assert teacher.poll() is None
    check_exactly_once(run_dir)
    assert "the teacher is gone" in (tmp_path / f"worker-{spec.run_id}.log").read_text()
