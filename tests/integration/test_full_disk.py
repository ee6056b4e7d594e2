"""A teacher whose disk fills up mid-run (a 16 MiB tmpfs holding the job's run directories): the run stops
on the teacher, which acknowledges nothing it could not make durable and says why, the worker is told and
exits, and once space is freed `cpdrl teacher --resume` and the worker's restart finish the run with every
episode applied once."""
from __future__ import annotations

import csv
import errno
import os
import subprocess

import pytest

from student_worker import EXIT_REFUSED
from tests.service_helpers import free_endpoint, read_log_records, teacher_process, tiny_job, wait_until, worker_process

pytestmark = pytest.mark.slow


@pytest.fixture
def small_disk(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(disk)], check=True)
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def fill(disk) -> None:
    """Write until the disk is full."""
    with open(disk / "filler", "wb") as f:
        try:
            while True:
                f.write(b"\0" * (1 << 16))
                f.flush()
        except OSError as error:
            assert error.errno == errno.ENOSPC


def spooled(worker_out, run_id) -> set[int]:
    return {int(p.stem) for p in (worker_out / run_id / "student").glob("spool-*/*.episode")}


def test_a_full_disk_stops_the_run_acknowledging_only_what_is_durable_and_resume_finishes_it(small_disk, tmp_path):
    job = tiny_job(tmp_path, methods=["currot"], epochs=4, curriculum={"currot": {"n_update": 10}},
                   out=str(small_disk / "runs"))
    run_id = job.runs()[0].run_id
    run_dir = small_disk / "runs" / run_id
    worker_out = tmp_path / "worker"  # the worker's own host: not the full disk
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path) as teacher:
        worker = worker_process(job, run_id, endpoint, tmp_path, out=worker_out)
        wait_until(lambda: (run_dir / "episodes.log").exists() and len(read_log_records(run_dir)) >= 15
                   or worker.poll() is not None, timeout=120, what="15 applied episodes")
        assert worker.poll() is None, "the run ended before the disk filled"
        fill(small_disk)
        assert worker.wait(timeout=120) == EXIT_REFUSED  # told that its run stopped on the teacher
        assert teacher.poll() is None  # the teacher itself goes on
        log = (tmp_path / "teacher.log").read_text()
        assert f"run {run_id} failed and is stopped" in log and "No space left on device" in log
        durable = {r.seq for r in read_log_records(run_dir)}
        waiting = spooled(worker_out, run_id)
        sent = max(durable | waiting) + 1
        assert durable | waiting == set(range(sent))  # every episode durable or still spooled: none acked and lost
    (small_disk / "filler").unlink()
    with teacher_process(job, endpoint, tmp_path, resume=True) as teacher:
        worker = worker_process(job, run_id, endpoint, tmp_path, out=worker_out)
        assert worker.wait(timeout=240) == 0, (tmp_path / f"worker-{run_id}.log").read_text()[-3000:]
        assert teacher.poll() is None
    records = read_log_records(run_dir)
    assert [r.seq for r in records] == list(range(len(records))) and len(records) > sent - 1
    assert len({r.context_id for r in records}) == len(records)
    with open(run_dir / "evaluations.csv", newline="") as f:
        assert sorted({int(row["epoch"]) for row in csv.DictReader(f)}) == [0, 1, 2, 3]
