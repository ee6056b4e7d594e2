"""deploy/slurm/workers.sbatch under a real Slurm (deploy/slurm/local_cluster.py: munged, slurmctld and
slurmd on this host, task/affinity), submitted as the README says, against `cpdrl sweep --listen` on
127.0.0.1: two array tasks of one CPU each serve a sweep and end by themselves once it is done; and a task
cancelled while it trains hands its run to the other, which finishes it from the teacher's copy."""
from __future__ import annotations

import json
import re
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.slurm import local_cluster
from deploy.slurm.local_cluster import LocalCluster
from teacher_service.leases import FINISHED_FILE
from tests.integration.test_pulling_workers import LEASE_MS, stored_epoch, sweep_process, two_runs, wait_ok
from tests.service_helpers import free_endpoint, read_log_records, stop, wait_until

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "deploy/slurm/workers.sbatch"
SUBMIT = ["--array=0-1", "--cpus-per-task=1", "--mem-per-cpu=1G"]  # the README's: two tasks fit a 2-core node


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[LocalCluster]:
    reason = local_cluster.available()
    if reason:
        pytest.skip(f"no local Slurm: {reason}")
    with LocalCluster(tmp_path_factory.mktemp("slurm")) as started:
        yield started


def submit(cluster: LocalCluster, endpoint: str, namespace: str, tmp_path: Path) -> str:
    """`CPDRL_TEACHER=ENDPOINT sbatch --array=0-1 --cpus-per-task=1 --mem-per-cpu=1G workers.sbatch`, from
    tmp_path (the tasks' output files go there), with this interpreter's cpdrl."""
    env = {"CPDRL_TEACHER": endpoint, "CPDRL": f"{sys.executable} -m cpdrl -v", "CPDRL_NAMESPACE": namespace,
           "CPDRL_OUT": str(tmp_path / "worker"), "CPDRL_WORKER_ARGS": f"--lease-ms {LEASE_MS}"}
    return cluster.sbatch([*SUBMIT, str(SCRIPT)], env=env, cwd=tmp_path)


def output(tmp_path: Path, job: str, task: int) -> str:
    path = tmp_path / f"cpdrl-workers-{job}_{task}.out"  # the script's own #SBATCH --output
    return path.read_text() if path.exists() else ""


def leased_runs(log: str) -> list[str]:
    """The runs a task's pulling workers leased, in order."""
    return re.findall(r": run (\S+) leased \(lease", log)


def ended(tasks: list[dict]) -> bool:
    return len(tasks) == 2 and all(t["JobState"] not in ("PENDING", "RUNNING", "COMPLETING") for t in tasks)


def test_two_tasks_serve_a_sweep_each_with_a_worker_per_cpu_and_end_by_themselves(cluster, tmp_path):
    config, job = two_runs(tmp_path, f"slurm{id(tmp_path)}", seeds=(1, 2, 3, 4))
    endpoint, results = free_endpoint(), tmp_path / "results"
    sweep = sweep_process(config, endpoint, results, tmp_path)
    array = submit(cluster, endpoint, job.namespace, tmp_path)
    try:
        wait_ok(sweep, tmp_path / "sweep.log", timeout=300)
        tasks = cluster.wait_for(array, ended, timeout=60)
    finally:
        stop(sweep)
        cluster.run(["scancel", array])
    logs = [output(tmp_path, array, task) for task in (0, 1)]
    assert [(t["JobState"], t["ExitCode"]) for t in tasks] == [("COMPLETED", "0:0")] * 2, logs
    for log in logs:
        # The task was given one CPU (task/affinity) and ran one pulling worker for it.
        (workers, cpus, listed), = re.findall(r"(\d+) pulling workers, (\d+) CPUs \((\S+)\)", log)
        assert int(workers) == int(cpus) == 1 and re.fullmatch(r"\d+", listed), log
        assert len(set(re.findall(r"cpdrl worker (\S+): run \S+ leased", log))) == int(workers)
        assert "the job is done" in log
    served = [run for log in logs for run in leased_runs(log)]
    assert sorted(served) == sorted(spec.run_id for spec in job.runs())  # each run served once
    for spec in job.runs():
        assert json.loads((results / spec.run_id / "record.json").read_text())["moves"] == 0


def test_a_cancelled_task_hands_its_run_back_and_the_other_task_finishes_it(cluster, tmp_path):
    config, job = two_runs(tmp_path, f"slcancel{id(tmp_path)}", seeds=(1, 2), epochs=6)
    endpoint, results = free_endpoint(), tmp_path / "results"
    run_dir = {spec.run_id: Path(job.out) / spec.run_id for spec in job.runs()}
    sweep = sweep_process(config, endpoint, results, tmp_path)
    array = submit(cluster, endpoint, job.namespace, tmp_path)

    def training_in_task_0() -> str | None:
        return next((run for run in leased_runs(output(tmp_path, array, 0))
                     if stored_epoch(run_dir[run]) >= 1 and not (run_dir[run] / FINISHED_FILE).exists()), None)

    try:
        wait_until(lambda: training_in_task_0() is not None, 180, "task 0 training a run, checkpointed at the teacher")
        moved = training_in_task_0()
        cluster.run(["scancel", f"{array}_0"])
        moved_at = stored_epoch(run_dir[moved])
        wait_ok(sweep, tmp_path / "sweep.log", timeout=300)
        tasks = cluster.wait_for(array, ended, timeout=60)
    finally:
        stop(sweep)
        cluster.run(["scancel", array])
    first, second = output(tmp_path, array, 0), output(tmp_path, array, 1)
    assert [t["JobState"] for t in tasks] == ["CANCELLED", "COMPLETED"], (first, second)
    assert tasks[1]["ExitCode"] == "0:0" and "the job is done" in second
    assert "interrupted; stopped" in first  # the puller stopped its child and released the lease
    assert moved in leased_runs(second)
    assert re.search(rf"resumed the learner at epoch (\d+) from the teacher's copy \(taken by \S+-{moved}\)", second)
    resumed_at = int(re.search(r"resumed the learner at epoch (\d+) from the teacher's copy", second).group(1))
    assert resumed_at >= moved_at >= 1
    for spec in job.runs():
        record = json.loads((results / spec.run_id / "record.json").read_text())
        assert record["moves"] == (spec.run_id == moved)
        records = read_log_records(run_dir[spec.run_id])
        assert len({r.context_id for r in records}) == len(records)  # no episode applied twice
        assert len((run_dir[spec.run_id] / "evaluations.csv").read_text().splitlines()) - 1 == job.epochs
