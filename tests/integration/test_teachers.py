"""Several teachers sharing one job (`cpdrl sweep --teachers 2`), as processes behind a Zenoh router: each
owns every second run of the job, workers and pulling workers reach whichever owns their run through the
router, `cpdrl status` sees every run, and after Ctrl-C a resumed teacher restores its own runs only."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from cpdrl.config import load_job
from tests.service_helpers import (
    SPAWNED,
    cpdrl_command,
    free_endpoint,
    read_log_records,
    stop,
    tiny_job_file,
    wait_until,
)

pytestmark = pytest.mark.slow


def four_runs(tmp_path: Path, epochs: int, listen: str = "") -> Path:
    """Four tiny runs (tests/service_helpers.TINY), two side by side; `listen`: the endpoint local runs are
    served on (the router's, with two teachers)."""
    config, _ = tiny_job_file(tmp_path, methods=["currot", "random"], seeds=[1, 2], epochs=epochs, workers=2,
                              namespace=f"teach{os.getpid()}{int(time.time() * 1000) % 100000}",
                              curriculum={"currot": {"n_update": 10}}, network={"listen": [listen]} if listen else {})
    return config


def sweep(config: Path, tmp_path: Path, log: str, *args: str) -> subprocess.Popen:
    process = subprocess.Popen(
        cpdrl_command("-v", "sweep", str(config), "--teachers", "2", "--results", str(tmp_path / "results"), *args),
        stdout=open(tmp_path / log, "w"), stderr=subprocess.STDOUT, start_new_session=True)
    SPAWNED.append(process)
    return process


def served(log: Path) -> dict[str, list[str]]:
    """teacher id -> the runs it said it serves."""
    return {m.group(1): m.group(2).split() for m in re.finditer(r"\(teacher (t\d+): ([^)]*)\)", log.read_text())}


def applied(run_dir: Path) -> int:
    return len(read_log_records(run_dir)) if (run_dir / "episodes.log").exists() else 0


def test_two_teachers_share_a_sweep_and_each_resumes_only_its_own_runs(tmp_path):
    endpoint = free_endpoint()
    config = four_runs(tmp_path, epochs=5, listen=endpoint)
    job = load_job(config)
    runs = [spec.run_id for spec in job.runs()]
    out = Path(job.out)
    first = sweep(config, tmp_path, "first.log")
    first_log = tmp_path / "first.log"
    try:
        # The first two runs (one per teacher) train side by side: Ctrl-C once both have applied episodes.
        wait_until(lambda: all(applied(out / run) > 10 for run in runs[:2]), 180, "both first runs training")
        os.killpg(first.pid, signal.SIGINT)
        assert first.wait(timeout=60) == 130, first_log.read_text()[-3000:]
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    assert served(first_log) == {"t0": runs[0::2], "t1": runs[1::2]}
    applied_before = {run: applied(out / run) for run in runs[:2]}
    second = sweep(config, tmp_path, "second.log", "--resume")
    wait_until(lambda: "teacher serving" in (tmp_path / "second.log").read_text(), 60, "the resumed teachers")
    status = subprocess.run(cpdrl_command("status", "--connect", endpoint, "--namespace", job.namespace),
                            capture_output=True, text=True, timeout=60)
    assert all(run in status.stdout for run in runs), status.stdout + status.stderr  # both teachers' runs
    assert second.wait(timeout=300) == 0, (tmp_path / "second.log").read_text()[-3000:]
    second_log = (tmp_path / "second.log").read_text()
    for run in runs:
        record = json.loads((tmp_path / "results" / run / "record.json").read_text())
        assert record["run_id"] == run
        resumed = re.findall(rf"run {re.escape(run)} resumed at (\d+) applied episodes", second_log)
        if run in applied_before:  # restored once, by its owner: never by the other teacher too
            assert len(resumed) == 1 and int(resumed[0]) >= applied_before[run] > 0, resumed
        records = read_log_records(out / run)
        assert len({r.context_id for r in records}) == len(records)
    assert served(tmp_path / "second.log") == {"t0": runs[0::2], "t1": runs[1::2]}


def test_a_pulling_worker_serves_the_runs_of_both_teachers(tmp_path):
    config = four_runs(tmp_path, epochs=1)
    job = load_job(config)
    endpoint = free_endpoint()
    teachers = sweep(config, tmp_path, "sweep.log", "--listen", endpoint)
    puller_log = tmp_path / "puller.log"
    puller = subprocess.Popen(cpdrl_command("worker", "--connect", endpoint, "--namespace", job.namespace, "--out",
                                            str(tmp_path / "host"), "--worker-id", "host"),
                              stdout=open(puller_log, "w"), stderr=subprocess.STDOUT)
    SPAWNED.append(puller)
    try:
        assert puller.wait(timeout=300) == 0, puller_log.read_text()[-3000:]
        assert teachers.wait(timeout=60) == 0, (tmp_path / "sweep.log").read_text()[-3000:]
    finally:
        stop(puller)
        stop(teachers)
    leases = re.findall(r"run (\S+) leased \(lease \S+, teacher (t\d)\)", puller_log.read_text())
    owners = {spec.run_id: f"t{i % 2}" for i, spec in enumerate(job.runs())}  # every second run each
    assert sorted(leases) == sorted(owners.items())  # each run once, from the teacher that owns it
    assert "the job is done" in puller_log.read_text()
    for run in owners:
        assert (tmp_path / "results" / run / "record.json").exists()
