"""The student worker process: joins one run over Zenoh and trains its SB3 learner on the dealt contexts.

The learner's env is a client.TeacherContexts over the worker's TeacherConnection, as any learner's
would be; this module adds what an SB3 run needs around it: the learner checkpoint at every
evaluation, kept on this host and sent to the teacher, a restart from the newer of the two (so a run
whose host was lost goes on from its last checkpoint on another one), and the summary file.
"""
from __future__ import annotations

import json
import logging
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import zenoh

from protocol.runspec import RunSpec, config_hash
from student_worker.checkpoints import LearnerCheckpoints
from student_worker.client import TeacherContexts
from student_worker.connection import TeacherConnection, default_worker_id
from student_worker.evaluation import EvaluationResult
from student_worker.learner_state import CheckpointRefused
from student_worker.session import WorkerRefused
from student_worker.training import Student

__all__ = ["StudentWorker", "WorkerRefused", "default_worker_id"]
log = logging.getLogger("cpdrl.worker")


class StudentWorker:
    def __init__(
        self, session: zenoh.Session, namespace: str, run_id: str, preset: str, out_dir: Path,
        worker_id: str | None = None, join_timeout_s: float = 120.0, lease_id: str = "",
        wrap_env: Callable[[gym.Env], gym.Env] | None = None,
    ) -> None:
        """`wrap_env`: a wrapper of the preset's env under the teacher's contexts (cpdrl.chaos's crashes)."""
        self.out_dir = Path(out_dir) / run_id / "student"
        self.connection = TeacherConnection(
            session, namespace, run_id, preset, self.out_dir, worker_id=worker_id, join_timeout_s=join_timeout_s,
            lease_id=lease_id,
        )
        self.worker_id = self.connection.worker_id
        self.student: Student | None = None
        self.checkpoints: LearnerCheckpoints | None = None
        self.wrap_env = wrap_env or (lambda env: env)

    def join(self) -> RunSpec:
        return self.connection.join()

    def run(self, ack_timeout_s: float = 60.0) -> RunSpec:
        """Join, continue from this worker's spool and checkpoint if it has them for this run, train
        the run's epochs, checkpoint at every evaluation, and wait for the last acks."""
        spec = self.join()
        self.checkpoints = LearnerCheckpoints(self.out_dir, config_hash(spec.to_config()), self.worker_id)
        self.student = Student(
            spec.resolved_preset(), spec.seed,
            lambda env: TeacherContexts(self.wrap_env(env), connection=self.connection),
            self.on_evaluation, total_epochs=spec.epochs, signals=self.connection.session.signals,
            policy=self.connection.session.needs_policy,
        )
        resent = self.connection.restore_spool()
        restored = self.checkpoints.restore(self.student)
        if resent:
            log.warning("resent %d unacknowledged episodes", resent)
        self.restore_from_teacher(newer_than=self.student.epoch if restored else -1)
        self.student.train(spec.epochs)
        self.save_checkpoint()
        try:
            self.connection.finish(ack_timeout_s)
        finally:
            self.write_summary()
        return spec

    def restore_from_teacher(self, newer_than: int) -> None:
        """Take the teacher's copy of the learner when it is of a later epoch than `newer_than` (this
        host's, -1 for none: a run that moved here from a lost host): the run goes on from its last
        checkpoint anywhere."""
        fetched = self.connection.fetch_checkpoint(newer_than)
        if fetched is None:
            return
        epoch, taken_by, data = fetched
        try:
            self.student.restore(data)
        except CheckpointRefused as error:
            log.warning("the teacher's learner checkpoint was refused (%s); going on without it", error)
            return
        log.warning("resumed the learner at epoch %d from the teacher's copy (taken by %s)", epoch, taken_by)

    def on_evaluation(self, epoch: int, env_steps: int, result: EvaluationResult) -> None:
        self.connection.report_evaluation(epoch, env_steps, result)
        self.save_checkpoint()

    def save_checkpoint(self) -> None:
        """On this host, then at the teacher (where any host finds it)."""
        data = self.checkpoints.save(self.student)
        self.connection.send_checkpoint(self.student.epoch, data)

    def write_summary(self) -> None:
        """What this worker sent and had acknowledged, for the operator (and the delivery tests)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        summary = {
            **self.connection.session.summary(),
            "env_steps": int(self.student.model.num_timesteps) if self.student else 0,
            "gradient_steps": int(self.student.model._n_updates) if self.student else 0,  # SB3's own count
        }
        (self.out_dir / f"summary-{self.worker_id}.json").write_text(json.dumps(summary, indent=2))

    def close(self) -> None:
        self.connection.close()
