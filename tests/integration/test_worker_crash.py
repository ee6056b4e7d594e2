"""Workers killed at random moments and a teacher frozen past its lease: nothing is lost or applied twice."""
import json
import random
import signal
import time

import pytest

from teacher_service.run_store import EpisodeLog
from tests.service_helpers import free_endpoint, read_log_records, teacher_process, tiny_job, wait_until, worker_process

pytestmark = pytest.mark.slow


def check_exactly_once(run_dir) -> list:
    records = read_log_records(run_dir)
    assert [r.seq for r in records] == list(range(len(records)))  # none lost, none twice, in order
    assert len({r.context_id for r in records}) == len(records)
    summary = json.loads(next((run_dir / "student").glob("summary-*.json")).read_text())
    assert summary["episodes_sent"] == len(records) and summary["unacked"] == []
    return records


def applied_count(run_dir) -> int:
    return sum(1 for _ in EpisodeLog.read(run_dir / "episodes.log"))


def joins(worker_log) -> int:
    return worker_log.read_text().count("joined run") if worker_log.exists() else 0


def test_a_worker_killed_ten_times_loses_nothing(tmp_path):
    job = tiny_job(tmp_path, methods=["currot"], epochs=5, curriculum={"currot": {"n_update": 10}})
    spec = job.runs()[0]
    run_dir = tmp_path / "runs" / spec.run_id
    endpoint = free_endpoint()
    rng = random.Random(0)
    # Kill moments are points in the run's progress, not in wall time, so a fast machine cannot finish
    # the run first: 5 epochs of 1024 steps are at least 52 episodes of at most 100 steps, and the log
    # only grows, since the teacher keeps what a killed worker sent. Every second kill lands in the
    # restarted worker's start-up; the others once it has joined and the log has reached the target,
    # with jitter into training, updates and checkpoints.
    targets = sorted(rng.sample(range(2, 48), 10))
    worker_log = tmp_path / f"worker-{spec.run_id}.log"
    kills = 0
    with teacher_process(job, endpoint, tmp_path) as teacher:
        joins_before, worker = 0, worker_process(job, spec.run_id, endpoint, tmp_path)
        for kill, target in enumerate(targets):
            if kill % 2:
                time.sleep(rng.uniform(0.0, 2.0))
            else:
                wait_until(lambda joins_before=joins_before, target=target, worker=worker:
                           (joins(worker_log) > joins_before and applied_count(run_dir) >= target)
                           or worker.poll() is not None, timeout=180, what=f"{target} applied episodes")
                time.sleep(rng.uniform(0.0, 0.5))
            assert worker.poll() is None, f"the run ended before kill {kills + 1}"
            worker.send_signal(signal.SIGKILL)
            worker.wait()
            kills += 1
            joins_before, worker = joins(worker_log), worker_process(job, spec.run_id, endpoint, tmp_path)
        assert worker.wait(timeout=300) == 0, worker_log.read_text()[-3000:]
        assert teacher.poll() is None
    assert kills == 10
    records = check_exactly_once(run_dir)
    assert len(records) > targets[-1]
    assert "resumed the learner" in worker_log.read_text()


def test_a_teacher_frozen_past_its_lease_loses_nothing(tmp_path):
    job = tiny_job(tmp_path, methods=["currot"], epochs=3, curriculum={"currot": {"n_update": 10}})
    spec = job.runs()[0]
    run_dir = tmp_path / "runs" / spec.run_id
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path, lease_ms=2000) as teacher:
        worker = worker_process(job, spec.run_id, endpoint, tmp_path, lease_ms=2000)
        wait_until(lambda: (run_dir / "trace.csv").exists()
                   and len((run_dir / "trace.csv").read_text().splitlines()) > 10,
                   timeout=120, what="episodes before the stall")
        teacher.send_signal(signal.SIGSTOP)
        time.sleep(6.0)  # three leases
        teacher.send_signal(signal.SIGCONT)
        assert worker.wait(timeout=240) == 0, (tmp_path / f"worker-{spec.run_id}.log").read_text()[-3000:]
        assert teacher.poll() is None
    check_exactly_once(run_dir)
    assert "the teacher is gone" in (tmp_path / f"worker-{spec.run_id}.log").read_text()
