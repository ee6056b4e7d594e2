"""Workers killed at random moments and a teacher frozen past its lease: nothing is lost or applied twice."""
import csv
import gzip
import json
import random
import re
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


def stored_epoch(run_dir) -> int:
    """The epoch of the teacher's copy of the run's learner checkpoint, -1 before the first."""
    meta = run_dir / "learner" / "checkpoint.json"
    return json.loads(meta.read_text())["epoch"] if meta.exists() else -1


def test_a_run_moves_to_another_hosts_worker_and_resumes_its_learner_there(tmp_path):
    """Its worker killed for good once the teacher holds its epoch-2 learner checkpoint, the run is taken up
    by a worker of another id and out directory (another host's, which has no checkpoint of the run): it
    resumes the learner from the teacher's copy instead of from scratch, and the run finishes with every
    epoch evaluated once, every episode applied once and in order, and one move in its record."""
    from cpdrl.records import export_record

    job = tiny_job(tmp_path, methods=["currot"], epochs=4, curriculum={"currot": {"n_update": 10}})
    spec = job.runs()[0]
    run_dir = tmp_path / "runs" / spec.run_id
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path) as teacher:
        first = worker_process(job, spec.run_id, endpoint, tmp_path, worker_id="host-a", out=tmp_path / "host-a")
        wait_until(lambda: stored_epoch(run_dir) >= 2 or first.poll() is not None, timeout=180,
                   what="the teacher's copy of the epoch-2 learner")
        assert first.poll() is None, "the run ended before its worker was killed"
        first.send_signal(signal.SIGKILL)
        first.wait()
        moved_at = stored_epoch(run_dir)
        second = worker_process(job, spec.run_id, endpoint, tmp_path, worker_id="host-b", out=tmp_path / "host-b")
        log = tmp_path / f"worker-{spec.run_id}.log"
        assert second.wait(timeout=300) == 0, log.read_text()[-3000:]
        assert teacher.poll() is None
    assert (tmp_path / "host-b" / spec.run_id / "student" / "state.json").exists()  # its own checkpoint since
    assert f"resumed the learner at epoch {moved_at} from the teacher's copy (taken by host-a)" in log.read_text()
    records = read_log_records(run_dir)
    assert len({r.context_id for r in records}) == len(records)  # no episode applied twice
    for worker in ("host-a", "host-b"):
        seqs = [r.seq for r in records if r.worker_id == worker]
        assert seqs == list(range(len(seqs))) and seqs  # each worker's episodes in order, none lost
    # host-b trained only the epochs after the checkpoint: at most their steps (a fresh learner needs all 4)
    assert sum(len(r.rewards) for r in records if r.worker_id == "host-b") <= (4 - moved_at) * 1024
    with open(run_dir / "evaluations.csv", newline="") as f:
        assert [int(row["epoch"]) for row in csv.DictReader(f)] == [0, 1, 2, 3]
    with open(run_dir / "workers.csv", newline="") as f:
        assert [(row["worker_id"], row["moved"]) for row in csv.DictReader(f)] == [("host-a", "False"),
                                                                                   ("host-b", "True")]
    record = export_record(run_dir, tmp_path / "results", wall_time_s=1.0)
    assert json.loads((record / "record.json").read_text())["moves"] == 1
    with gzip.open(record / "trace.csv.gz", "rt") as f:
        episodes = [int(row["episode"]) for row in csv.DictReader(f)]
    assert episodes == list(range(len(records)))  # the trace has no gap where the run moved
    assert re.search(r"learner checkpoint of epoch \d+ stored", (tmp_path / "teacher.log").read_text())


def test_a_sac_worker_restarted_on_its_host_has_its_replay_buffer_back(tmp_path):
    """Killed once its epoch-1 checkpoint is on its host, the restarted SAC worker has the transitions its
    checkpoint names, and the run finishes with nothing lost or applied twice."""
    job = tiny_job(tmp_path, preset="sparse_goal_reaching", methods=["currot"], epochs=3, ppo={},
                   sac={"learning_starts": 100, "batch_size": 32},
                   evaluation={"epoch_steps": 600, "eval_every": 1, "eval_episodes": 3},
                   curriculum={"currot": {"n_update": 5}})
    spec = job.runs()[0]
    run_dir = tmp_path / "runs" / spec.run_id
    state_file = run_dir / "student" / "state.json"
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path) as teacher:
        worker = worker_process(job, spec.run_id, endpoint, tmp_path)
        wait_until(lambda: (state_file.exists() and json.loads(state_file.read_text())["epoch"] >= 1)
                   or worker.poll() is not None, timeout=180, what="the epoch-1 checkpoint on the host")
        assert worker.poll() is None, "the run ended before its worker was killed"
        worker.send_signal(signal.SIGKILL)
        worker.wait()
        saved = json.loads(state_file.read_text())["replay_buffer"]
        worker = worker_process(job, spec.run_id, endpoint, tmp_path)
        log = tmp_path / f"worker-{spec.run_id}.log"
        assert worker.wait(timeout=300) == 0, log.read_text()[-3000:]
        assert teacher.poll() is None
    assert saved["transitions"] >= 600
    assert f"restored its replay buffer of {saved['transitions']} transitions" in log.read_text()
    records = read_log_records(run_dir)
    assert len({r.context_id for r in records}) == len(records)
    assert [r.seq for r in records] == list(range(len(records)))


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
