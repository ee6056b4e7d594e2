"""Stump Tracks through the service: maximum-length episodes arrive intact, and a tiny SAC run trains."""
import csv
import json

import pytest

from student_worker.scripted import ScriptedStudent
from teacher_service.run_store import EpisodeLog
from tests.service_helpers import client_session, free_endpoint, teacher_process, tiny_job, worker_process

pytestmark = pytest.mark.slow


def test_maximum_length_episodes_pass_intact(tmp_path):
    job = tiny_job(tmp_path, preset="stump_tracks_infeasible", methods=["sequence"], ppo={}, evaluation={})
    run_id = job.runs()[0].run_id
    endpoint = free_endpoint()
    count = 30
    with teacher_process(job, endpoint, tmp_path), client_session(endpoint) as session:
        student = ScriptedStudent(session, job.namespace, [run_id], job.preset, "big-0", episode_length=2000, seed=7)
        student.join()
        student.serve(count, timeout_s=120)
        student.close()
    logged = list(EpisodeLog.read(tmp_path / "runs" / run_id / "episodes.log"))
    assert len(student.sent[run_id]) == count
    assert logged == student.sent[run_id]  # byte for byte, in order, none lost, none twice
    assert len(logged[0]) > 400_000


def test_tiny_sac_run_through_the_service_steps_and_updates(tmp_path):
    job = tiny_job(
        tmp_path, preset="stump_tracks_trivial", methods=["cp_drl"], epochs=2, ppo={},
        sac={"learning_starts": 100, "batch_size": 64, "buffer_size": 10_000},
        evaluation={"epoch_steps": 1000, "eval_episodes": 3}, curriculum={"cp_drl": {"n_update": 2}},
    )
    # An update every 2 episodes: 2,000 steps of a walker may hold as few as 4 episodes (seen on 2026-12-18, on
    # a machine where the same seeds gave longer episodes than on the earlier ones: the 5th ran past 1,590 steps).
    spec = job.runs()[0]
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path):
        worker = worker_process(job, spec.run_id, endpoint, tmp_path)
        assert worker.wait(timeout=400) == 0, (tmp_path / f"worker-{spec.run_id}.log").read_text()[-3000:]
    run_dir = tmp_path / "runs" / spec.run_id
    with open(run_dir / "metrics.csv", newline="") as f:
        updates = list(csv.DictReader(f))
    assert len(updates) >= 1 and float(updates[0]["cp_drl/causal_misalignment"]) > 0
    summary = json.loads(next((run_dir / "student").glob("summary-*.json")).read_text())
    assert summary["gradient_steps"] >= 1
    with open(run_dir / "evaluations.csv", newline="") as f:
        evaluations = list(csv.DictReader(f))
    # epochs 0 and 1, and the end of the last one (the BW protocol tests at every epoch end)
    assert [int(e["epoch"]) for e in evaluations] == [0, 1, 2] and all(int(e["episodes"]) == 3 for e in evaluations)
