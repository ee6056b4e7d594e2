"""A teacher killed mid-run and resumed: workers reconnect by themselves, nothing acknowledged is lost or
applied twice, and the curriculum is bit for bit that of a run that never stopped."""
import csv
import signal
import time

from cpdrl.inprocess import run_in_process
from tests.service_helpers import free_endpoint, read_log_records, teacher_process, tiny_job, wait_until, worker_process


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_sigkilled_teacher_resumes_and_the_run_is_unchanged(tmp_path):
    job = tiny_job(tmp_path, methods=["cp_drl"], epochs=4, curriculum={"cp_drl": {"n_update": 5}})
    spec = job.runs()[0]
    run_dir = tmp_path / "runs" / spec.run_id
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path) as first:
        worker = worker_process(job, spec.run_id, endpoint, tmp_path)
        wait_until(lambda: (run_dir / "trace.csv").exists() and len(rows(run_dir / "trace.csv")) > 17,
                   timeout=120, what="episodes before the crash")
        first.send_signal(signal.SIGKILL)
        first.wait()
    applied_before = len(read_log_records(run_dir))
    time.sleep(2.0)  # the worker plays on into its credit window, then waits
    with teacher_process(job, endpoint, tmp_path, resume=True) as second:
        assert worker.wait(timeout=240) == 0, (tmp_path / f"worker-{spec.run_id}.log").read_text()[-3000:]
        assert second.poll() is None
    log = (tmp_path / "teacher.log").read_text()
    assert "resumed at" in log
    records = read_log_records(run_dir)
    assert len(records) > applied_before > 0
    assert [r.seq for r in records] == list(range(len(records)))  # one worker, no loss, no duplicate
    trace = rows(run_dir / "trace.csv")
    assert [int(r["episode"]) for r in trace] == list(range(len(records)))
    service_hashes = [r["state_hash"] for r in rows(run_dir / "metrics.csv")]
    record, _, _ = run_in_process(spec.resolved_preset(), spec.method, spec.seed, spec.epochs,
                                  window=spec.window, curriculum_options=spec.curriculum)
    assert service_hashes == [u["state_hash"] for u in record.updates]
