"""Through the network, the same learning as in-process: bit for bit, update after update."""
import csv

import pytest

from cpdrl.inprocess import run_in_process
from tests.service_helpers import free_endpoint, teacher_process, tiny_job, worker_process

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("window", [1, 2])
def test_service_equals_inprocess_after_every_update(tmp_path, window):
    job = tiny_job(tmp_path, methods=["cp_drl"], window=window, curriculum={"cp_drl": {"n_update": 5}})
    spec = job.runs()[0]
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path):
        worker = worker_process(job, spec.run_id, endpoint, tmp_path)
        assert worker.wait(timeout=240) == 0, (tmp_path / f"worker-{spec.run_id}.log").read_text()[-3000:]
    with open(tmp_path / "runs" / spec.run_id / "metrics.csv", newline="") as f:
        service = [row["state_hash"] for row in csv.DictReader(f)]

    record, _, _ = run_in_process(
        spec.resolved_preset(), spec.method, spec.seed, spec.epochs, window=window, curriculum_options=spec.curriculum
    )
    in_process = [row["state_hash"] for row in record.updates]
    assert len(in_process) >= 5
    assert service == in_process


# A fit every 2 labelled goals, the GAN's iterations few; goid_lb 0 so that goals the tiny job's learner
# never reaches are positive too and every fit trains the GAN.
GOAL_GAN_SHRUNK = {"fit_rate": 2, "gan_iters": 5, "pretrain_samples": 100, "pretrain_iters": 5, "goid_lb": 0.0}


def test_issue_12_curricula_equal_inprocess_through_one_teacher(tmp_path):
    """ACL, ALP-GMM, GoalGAN, SPRL, PLR and VDS served side by side by one teacher: every report's state hash
    as in-process (PLR's scores hold the learner's value estimates and VDS acts with the learner's policy:
    the worker's equal the in-process learner's). Three epochs, each method reporting often enough for 6-9
    reports in them (ALP-GMM fits at most 5 components, so that it may fit every 5 episodes)."""
    job = tiny_job(tmp_path, methods=["acl", "alp_gmm", "goal_gan", "sprl", "plr", "vds"], epochs=3,
                   curriculum={"acl": {"report_every": 5}, "alp_gmm": {"fit_rate": 5, "max_components": 5},
                               "goal_gan": GOAL_GAN_SHRUNK, "sprl": {"episodes_per_update": 5},
                               "plr": {"report_every": 5},
                               "vds": {"steps_per_update": 500, "replay_size": 4096, "n_samples": 200}})
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path):
        workers = {spec.run_id: worker_process(job, spec.run_id, endpoint, tmp_path) for spec in job.runs()}
        for run_id, worker in workers.items():
            assert worker.wait(timeout=240) == 0, (tmp_path / f"worker-{run_id}.log").read_text()[-3000:]
    compared = {}
    for spec in job.runs():
        with open(tmp_path / "runs" / spec.run_id / "metrics.csv", newline="") as f:
            service = [row["state_hash"] for row in csv.DictReader(f)]
        record, _, _ = run_in_process(spec.resolved_preset(), spec.method, spec.seed, spec.epochs,
                                      window=spec.window, curriculum_options=spec.curriculum)
        assert service == [row["state_hash"] for row in record.updates], spec.method
        compared[spec.method] = len(service)
    assert min(compared.values()) >= 5 and len(compared) == 6, compared
