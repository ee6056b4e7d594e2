"""A student's learner checkpoint on its own host: the learner after an epoch (student_worker.learner_state,
parameters only), and the state file naming it.

Each file is written whole and renamed, so a crash leaves either the old checkpoint or the new one.
The state file carries the run's config hash, the worker id and the checkpoint's digest: a checkpoint
of another run or worker, or a damaged one, is never loaded.
"""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from student_worker.learner_state import CheckpointRefused, digest
from student_worker.training import Student

log = logging.getLogger("cpdrl.worker")
STATE = "state.json"
LEARNER = "learner.pt"


class LearnerCheckpoints:
    def __init__(self, directory: Path, config_hash: str, worker_id: str) -> None:
        self.dir = directory
        self.config_hash = config_hash
        self.worker_id = worker_id

    def save(self, student: Student) -> bytes:
        """Write the learner's checkpoint; returns its bytes (what the worker also sends its teacher)."""
        data = student.learner_state()
        self.dir.mkdir(parents=True, exist_ok=True)
        _replace(self.dir / LEARNER, data)
        state = {"config_hash": self.config_hash, "worker_id": self.worker_id, "epoch": student.epoch,
                 "learner": LEARNER, "sha256": digest(data)}
        _replace(self.dir / STATE, json.dumps(state).encode())
        return data

    def epoch(self) -> int | None:
        """The epoch of this worker's checkpoint of this run, None if it has none."""
        state = self._state()
        return None if state is None else int(state["epoch"])

    def restore(self, student: Student) -> bool:
        """Put the learner back to its last checkpoint (it rolls back; the teacher loses nothing)."""
        state = self._state()
        if state is None:
            return False
        data = (self.dir / LEARNER).read_bytes()
        if digest(data) != state["sha256"]:
            log.warning("%s does not match its digest in %s; starting the learner afresh", LEARNER, STATE)
            return False
        try:
            student.restore(data)
        except CheckpointRefused as error:
            log.warning("%s refused (%s); starting the learner afresh", self.dir / LEARNER, error)
            return False
        log.warning("resumed the learner at epoch %d from its checkpoint on this host", student.epoch)
        return True

    def _state(self) -> dict | None:
        state_file = self.dir / STATE
        if not state_file.exists():
            return None
        state = json.loads(state_file.read_text())
        if state.get("config_hash") != self.config_hash or state.get("worker_id") != self.worker_id:
            log.info("%s belongs to another run or worker", state_file)
            return None
        if "sha256" not in state:  # an SB3 zip of cpdrl before protocol 5: never unpickled
            log.warning("%s names an SB3 zip checkpoint, which cpdrl no longer loads", state_file)
            return None
        return state


def _replace(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
