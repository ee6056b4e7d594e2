"""The service across three hosts (network namespaces on one machine, deploy/netns.py) with the shipped
Zenoh configs: a teacher host and two worker hosts, each with its own address; then a worker host cut off
for 15 s mid-run and plugged back in."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from cpdrl.config import JobConfig
from deploy import netns
from tests.service_helpers import cpdrl_command, lab_or_skip, read_log_records, stop, tiny_job, wait_until

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy" / "zenoh"
PORT = 7447
LEASE_MS = 2000
HOSTS = ["teacher", "worker1", "worker2"]
WORKER_HOSTS = HOSTS[1:]


@pytest.fixture
def lab():
    yield from lab_or_skip(HOSTS)


def teacher_in(lab: netns.Lab, job: JobConfig, tmp_path: Path, config: Path, endpoint: str) -> subprocess.Popen:
    """`cpdrl teacher` on the teacher host, listening on `endpoint`, logging to tmp_path/teacher.log."""
    job_file = tmp_path / "job.json"
    job_file.write_text(json.dumps(job.to_dict()))
    command = cpdrl_command("-v", "teacher", "--job-json", str(job_file), "--zenoh-config", str(config),
                            "--listen", endpoint, "--lease-ms", str(LEASE_MS))
    return lab.popen("teacher", command, cwd=REPO, stdout=open(tmp_path / "teacher.log", "a"), stderr=subprocess.STDOUT)


def worker_in(lab: netns.Lab, host: str, job: JobConfig, run_id: str, tmp_path: Path,
              endpoint: str) -> subprocess.Popen:
    """A real learning worker on `host`, the shipped worker.json5 with the teacher's address given."""
    command = cpdrl_command("-v", "worker", "--run", run_id, "--preset", job.preset, "--namespace", job.namespace,
                            "--zenoh-config", str(DEPLOY / "worker.json5"), "--connect", endpoint,
                            "--out", job.out, "--lease-ms", str(LEASE_MS), "--worker-id", host)
    return lab.popen(host, command, cwd=REPO, stdout=open(tmp_path / f"{host}.log", "a"), stderr=subprocess.STDOUT)


def two_run_job(tmp_path: Path, epochs: int) -> JobConfig:
    return tiny_job(tmp_path, methods=["currot"], seeds=[1, 2], epochs=epochs,
                    curriculum={"currot": {"n_update": 10}}, namespace=f"mh{os.getpid()}")


def summary_of(run_dir: Path, worker_id: str) -> dict[str, Any]:
    return json.loads((run_dir / "student" / f"summary-{worker_id}.json").read_text())


def assert_each_episode_applied_once(run_dir: Path, worker_id: str) -> list[Any]:
    """The teacher's durable log holds exactly what the worker says it sent: each (worker, seq) and each
    context once, all acknowledged."""
    summary = summary_of(run_dir, worker_id)
    records = read_log_records(run_dir)
    pairs = [(r.worker_id, r.seq) for r in records]
    contexts = [r.context_id for r in records]
    assert len(pairs) == len(set(pairs)), "an episode was applied twice"
    assert len(contexts) == len(set(contexts)), "a context was completed twice"
    assert set(pairs) == {(worker_id, seq) for seq in range(summary["episodes_sent"])}
    assert summary["episodes_acked"] == summary["episodes_sent"] and summary["unacked"] == []
    assert summary["foreign_contexts"] == 0
    trace = (run_dir / "trace.csv").read_text().splitlines()[1:]
    assert sorted(int(line.split(",")[1]) for line in trace) == sorted(contexts)
    return records


def trace_rows(run_dir: Path) -> int:
    trace = run_dir / "trace.csv"
    return max(0, len(trace.read_text().splitlines()) - 1) if trace.exists() else 0


def wait_all(workers: dict[str, subprocess.Popen], tmp_path: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    for host, process in workers.items():
        try:
            code = process.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            code = None
        assert code == 0, f"{host} exited {code}:\n" + (tmp_path / f"{host}.log").read_text()[-3000:]


def log_times(path: Path, pattern: str) -> list[float]:
    """Wall-clock times (s since the epoch) of the log lines matching `pattern`."""
    times = []
    for line in path.read_text().splitlines():
        if re.search(pattern, line):
            stamp = time.strptime(line[:19], "%Y-%m-%d %H:%M:%S")
            times.append(time.mktime(stamp) + int(line[20:23]) / 1000)
    return times


def test_lab_hosts_reach_each_other_and_nothing_else(lab):
    teacher = lab.address("teacher")
    for host in WORKER_HOSTS:
        routes = lab.run(host, ["ip", "route"]).stdout
        assert "default" not in routes and routes.count("\n") == 1, routes
    probe = ("import socket,sys; s=socket.socket(); s.settimeout(2); "
             "print(s.connect_ex((sys.argv[1], int(sys.argv[2]))))")
    listener = lab.popen("teacher", [sys.executable, "-c",
                                     f"import socket; s=socket.socket(); s.bind(('{teacher}', {PORT})); "
                                     "s.listen(); s.accept()"])
    try:
        time.sleep(0.3)
        assert lab.run("worker1", [sys.executable, "-c", probe, teacher, str(PORT)]).stdout.strip() == "0"
        # worker2's own loopback
        assert lab.run("worker2", [sys.executable, "-c", probe, "127.0.0.1", str(PORT)]).stdout.strip() != "0"
    finally:
        stop(listener, timeout=1)
    unreachable = lab.run("worker1", [sys.executable, "-c",
                                      "import socket; socket.create_connection(('192.0.2.1', 9), 1)"])
    assert "Network is unreachable" in unreachable.stderr


def test_a_worker_on_each_host_finishes_its_run(lab, tmp_path):
    job = two_run_job(tmp_path, epochs=3)
    endpoint = f"tcp/{lab.address('teacher')}:{PORT}"
    runs = [spec.run_id for spec in job.runs()]
    teacher = teacher_in(lab, job, tmp_path, DEPLOY / "teacher.json5", endpoint)
    try:
        workers = {host: worker_in(lab, host, job, run_id, tmp_path, endpoint)
                   for host, run_id in zip(WORKER_HOSTS, runs)}
        wait_all(workers, tmp_path, timeout=300)
        assert teacher.poll() is None, (tmp_path / "teacher.log").read_text()[-3000:]
    finally:
        stop(teacher)
    for host, run_id in zip(WORKER_HOSTS, runs):
        records = assert_each_episode_applied_once(tmp_path / "runs" / run_id, host)
        assert {r.run_id for r in records} == {run_id} and len(records) > 0
        assert len((tmp_path / "runs" / run_id / "evaluations.csv").read_text().splitlines()) - 1 == job.epochs


def test_a_partitioned_worker_host_resumes_and_loses_nothing(lab, tmp_path):
    """worker1 is unplugged for 15 s mid-run: both sides' leases expire (the teacher takes its contexts
    back, the worker sees the teacher's token go), then the link returns and the worker rejoins alone."""
    job = two_run_job(tmp_path, epochs=4)
    endpoint = f"tcp/{lab.address('teacher')}:{PORT}"
    runs = dict(zip(WORKER_HOSTS, [spec.run_id for spec in job.runs()]))
    cut_dir, other_dir = (tmp_path / "runs" / runs[host] for host in WORKER_HOSTS)
    teacher_log, cut_log = tmp_path / "teacher.log", tmp_path / "worker1.log"
    teacher = teacher_in(lab, job, tmp_path, DEPLOY / "teacher.json5", endpoint)
    try:
        workers = {host: worker_in(lab, host, job, runs[host], tmp_path, endpoint) for host in WORKER_HOSTS}
        wait_until(lambda: trace_rows(cut_dir) >= 15, timeout=180, what="worker1's first episodes")
        before = {"cut": trace_rows(cut_dir), "other": trace_rows(other_dir)}
        cut_at = time.time()
        with lab.partition("worker1", seconds=15):
            wait_until(lambda: "worker worker1 gone" in teacher_log.read_text(), timeout=10,
                       what="the teacher to notice the cut")
            wait_until(lambda: "the teacher is gone" in cut_log.read_text(), timeout=10,
                       what="worker1 to notice the cut")
        restored_at = time.time()
        during = {"cut": trace_rows(cut_dir), "other": trace_rows(other_dir)}
        wait_until(lambda: "the teacher is back" in cut_log.read_text(), timeout=60,
                   what="worker1 to see the teacher again")
        wait_all(workers, tmp_path, timeout=300)
        assert teacher.poll() is None, teacher_log.read_text()[-3000:]
    finally:
        stop(teacher)
    records = assert_each_episode_applied_once(cut_dir, "worker1")
    assert_each_episode_applied_once(other_dir, "worker2")
    # Only worker1 was cut off: at most its credit window (W = 2) of episodes landed during the cut, while
    # worker2 went on (it shares 2 cores with a learner, so it is only asked to make some progress).
    assert during["cut"] - before["cut"] <= job.window
    assert during["other"] > before["other"]
    joined = log_times(teacher_log, r"run \S+: worker worker1 joined")
    back = log_times(cut_log, "the teacher is back")
    assert len(joined) == 2 and joined[1] > restored_at - 1, joined  # the second join is the rejoin after the cut
    assert len({r.worker_id for r in records}) == 1
    facts = {
        "applied_before_cut": before, "applied_at_restore": during, "episodes_total": len(records),
        "teacher_noticed_after_s": log_times(teacher_log, "worker worker1 gone")[0] - cut_at,
        "worker_noticed_after_s": log_times(cut_log, "the teacher is gone")[0] - cut_at,
        "worker_rejoined_after_restore_s": back[0] - restored_at,
    }
    (tmp_path / "partition-facts.json").write_text(json.dumps(facts, indent=2))
    print("partition:", json.dumps(facts))
