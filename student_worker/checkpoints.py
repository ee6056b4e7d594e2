"""A student's learner checkpoint: the SB3 model after an epoch, and the state file naming it.

Each file is written whole and renamed, so a crash leaves either the old checkpoint or the new one.
The state file carries the run's config hash and the worker id: a checkpoint of another run or worker
is never loaded.
"""
from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

from student_worker.training import Student

log = logging.getLogger("cpdrl.worker")
STATE = "state.json"


class LearnerCheckpoints:
    def __init__(self, directory: Path, config_hash: str, worker_id: str) -> None:
        self.dir = directory
        self.config_hash = config_hash
        self.worker_id = worker_id

    def save(self, student: Student) -> None:
        epoch = student.epoch
        self.dir.mkdir(parents=True, exist_ok=True)
        model = self.dir / f"model-{epoch:05d}.zip"
        tmp = self.dir / "model.tmp.zip"
        student.model.save(tmp)
        os.replace(tmp, model)
        state = {"config_hash": self.config_hash, "worker_id": self.worker_id, "epoch": epoch, "model": model.name}
        (self.dir / "state.tmp.json").write_text(json.dumps(state))
        os.replace(self.dir / "state.tmp.json", self.dir / STATE)
        for old in self.dir.glob("model-*.zip"):
            if old != model:
                old.unlink()
        shutil.copyfile(model, self.dir / "model.zip")  # the latest, under a stable name

    def restore(self, student: Student) -> bool:
        """Put the learner back to its last checkpoint (it rolls back; the teacher loses nothing)."""
        state_file = self.dir / STATE
        if not state_file.exists():
            return False
        state = json.loads(state_file.read_text())
        if state["config_hash"] != self.config_hash or state["worker_id"] != self.worker_id:
            log.warning("%s belongs to another run or worker; starting the learner afresh", state_file)
            return False
        student.restore(self.dir / state["model"], int(state["epoch"]))
        log.warning("resumed the learner at epoch %d", state["epoch"])
        return True
