"""A student's learner checkpoint on its own host: the learner after an epoch (student_worker.learner_state,
parameters only), an off-policy learner's replay buffer then (student_worker.replay_state), and the
state file naming them.

Each file is written whole and renamed, and the state file last, so a crash leaves either the old
checkpoint or the new one: a buffer's file is named by its epoch, and the one the old state names is
removed only once the new state is written. The state file carries the run's config hash, the worker id
and the learner's digest: a checkpoint of another run or worker, or a damaged one, is never loaded.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

from protocol.durable import atomic_write
from protocol.messages import digest
from student_worker.learner_state import CheckpointRefused
from student_worker.replay_state import load_replay_buffer, replay_buffer_of, save_replay_buffer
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
        atomic_write(self.dir / LEARNER, data)
        state = {"config_hash": self.config_hash, "worker_id": self.worker_id, "epoch": student.epoch,
                 "learner": LEARNER, "sha256": digest(data)}
        buffer = replay_buffer_of(student.model)
        if buffer is not None:
            name = f"replay-{student.epoch}.npz"
            state["replay_buffer"] = {"file": name, "transitions": save_replay_buffer(buffer, self.dir / name)}
        atomic_write(self.dir / STATE, json.dumps(state).encode())
        for old in self.dir.glob("replay-*.npz"):
            if old.name != state.get("replay_buffer", {}).get("file"):
                old.unlink()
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
        self._restore_replay_buffer(student, state)
        return True

    def _restore_replay_buffer(self, student: Student, state: dict) -> None:
        """The transitions the learner had at its checkpoint; a missing or refused buffer leaves it
        empty, as on a host the run moved to."""
        buffer, saved = replay_buffer_of(student.model), state.get("replay_buffer")
        if buffer is None or saved is None:
            return
        try:
            load_replay_buffer(buffer, self.dir / saved["file"], int(saved["transitions"]))
        except CheckpointRefused as error:
            log.warning("replay buffer refused (%s); the learner goes on with an empty one", error)
            return
        log.warning("restored its replay buffer of %d transitions", saved["transitions"])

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
