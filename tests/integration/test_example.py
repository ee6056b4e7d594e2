"""The bring-your-own-learner example, run as a user runs it: its own process against a real teacher.

It checks delivery, not learning: every episode the example finished reaches the teacher's log once,
the evaluations follow the run's schedule, and nothing is left unacknowledged in the spool.
"""
import csv
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.service_helpers import free_endpoint, read_log_records, teacher_process, tiny_job

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "own_learner_point_mass.py"
DONE = re.compile(r"done: (\d+) env steps trained, (\d+) episodes \((\d+) steps\) reported and acknowledged")


def test_the_own_learner_example_delivers_every_episode_once(tmp_path):
    job = tiny_job(
        tmp_path, methods=["currot"], epochs=3, ppo={"n_steps": 256, "batch_size": 64, "n_epochs": 1},
        evaluation={"eval_every": 2, "eval_episodes": 5},
    )
    spec = job.runs()[0]
    preset = spec.resolved_preset()
    endpoint = free_endpoint()
    spool_root = tmp_path / "client"
    with teacher_process(job, endpoint, tmp_path):
        example = subprocess.run(
            [sys.executable, str(EXAMPLE), "--run", spec.run_id, "--connect", endpoint,
             "--namespace", job.namespace, "--out", str(spool_root)],
            cwd=ROOT, capture_output=True, text=True, timeout=120, check=False,
        )
    assert example.returncode == 0, example.stdout + example.stderr[-3000:]
    assert sum(line.startswith("epoch ") for line in example.stdout.splitlines()) == spec.epochs
    trained, episodes, reported_steps = map(int, DONE.search(example.stdout).groups())
    assert trained == spec.epochs * preset.epoch_steps == 3 * 256  # the run's own budget by default

    records = read_log_records(tmp_path / "runs" / spec.run_id)
    assert sorted(r.seq for r in records) == list(range(episodes))
    assert sorted(r.context_id for r in records) == list(range(episodes))
    assert sum(len(r.rewards) for r in records) == reported_steps > trained - preset.max_episode_steps

    with open(tmp_path / "runs" / spec.run_id / "evaluations.csv") as rows:
        evaluated = [int(row["epoch"]) for row in csv.DictReader(rows)]
    schedule = [e for e in range(spec.epochs) if e % preset.eval_every == 0]
    schedule += [spec.epochs] if preset.eval_at_end else []
    assert evaluated == schedule == [0, 2]
    spools = list((spool_root / spec.run_id / "student").glob("spool-*"))
    assert spools and [path for spool in spools for path in spool.iterdir()] == []
