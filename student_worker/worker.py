"""The student worker process: joins one run over Zenoh and trains its learner on the contexts it is dealt.

Episodes and evaluations are published reliably with congestion control BLOCK and kept until the
teacher acknowledges them; unacknowledged ones are sent again after a while and whenever the teacher's
token reappears. Episodes are also spooled to disk; an evaluation lost with its worker is made again,
since a restarted worker evaluates its checkpoint's epoch again.
Zenoh callbacks only enqueue; everything else happens on the training thread.
"""
from __future__ import annotations

import json
import logging
import os
import queue
import shutil
import socket
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from protocol.codec import ProtocolError
from protocol.episode import Episode
from protocol.keys import RunKeys
from protocol.messages import EpisodeMessage, EvaluationMessage, Hello, Limits, Welcome, from_bytes, limits_for, to_bytes
from protocol.presets import get_preset
from protocol.runspec import RunSpec, config_hash
from student_worker.evaluation import EvaluationResult
from student_worker.training import Student

log = logging.getLogger("cpdrl.worker")
BLOCK, RELIABLE = zenoh.CongestionControl.BLOCK, zenoh.Reliability.RELIABLE
RESEND_AFTER_S = 5.0
STATE = "state.json"
POLL_S = 0.2


class Spool:
    """Episodes sent and not yet acknowledged, one file each, so a restarted worker can resend them.

    Written without fsync: they survive a crash of the process (the failure we guard against), not
    a power loss of the worker host.
    """

    def __init__(self, path: Path) -> None:
        self.path = path  # created at the first put: on one host the teacher makes the run directory first

    def put(self, seq: int, payload: bytes) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        tmp = self.path / f"{seq:09d}.tmp"
        tmp.write_bytes(payload)
        os.replace(tmp, self.path / f"{seq:09d}.episode")

    def remove(self, seq: int) -> None:
        (self.path / f"{seq:09d}.episode").unlink(missing_ok=True)

    def load(self) -> list[tuple[int, bytes]]:
        return [(int(p.stem), p.read_bytes()) for p in sorted(self.path.glob("*.episode"))]


class WorkerRefused(RuntimeError):
    """The teacher will not let this worker serve the run (wrong preset, protocol version, unknown run)."""


def default_worker_id(run_id: str) -> str:
    """<host>-<run>: stable across restarts, so a restarted worker finds its spool and checkpoint."""
    host = "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in socket.gethostname())[:20]
    return f"{host}-{run_id}"[-64:].lstrip("-._") or run_id


@dataclass
class _Unacked:
    payload: bytes
    sent_at: float


class StudentWorker:
    def __init__(
        self, session: zenoh.Session, namespace: str, run_id: str, preset: str, out_dir: Path,
        worker_id: str | None = None, join_timeout_s: float = 120.0,
    ) -> None:
        self.zenoh = session
        self.keys = RunKeys(namespace, run_id)
        self.worker_id = worker_id or default_worker_id(run_id)
        self.preset_name = preset
        self.limits: Limits = limits_for(get_preset(preset))
        self.out_dir = Path(out_dir) / run_id / "student"
        self.spool = Spool(self.out_dir / f"spool-{self.worker_id}")
        self.config_hash = ""
        self.join_timeout_s = join_timeout_s
        self.inbox: queue.Queue[tuple[str, Any]] = queue.Queue()
        self.contexts: deque[tuple[int, np.ndarray, int]] = deque()
        self.seen_context_ids: set[int] = set()
        self.unacked: dict[int, _Unacked] = {}  # episodes by seq
        self.unacked_evals: dict[int, _Unacked] = {}  # evaluations by epoch
        self.seq = 0
        self.current: tuple[int, int] | None = None  # (context_id, distribution version) of the episode in progress
        self.acked_total = 0
        self.foreign_contexts = 0
        self.student: Student | None = None
        self.joined = False
        self.teacher_lost = False
        put = self.inbox.put
        self._handles = [
            session.declare_subscriber(self.keys.contexts(self.worker_id), lambda s: put(("contexts", s.payload.to_bytes()))),
            session.declare_subscriber(self.keys.acks(self.worker_id), lambda s: put(("ack", s.payload.to_bytes()))),
            session.liveliness().declare_subscriber(self.keys.alive_teacher, lambda s: put(("teacher", s.kind)), history=True),
            session.declare_subscriber(self.keys.status, lambda s: put(("status", s.payload.to_bytes()))),
        ]
        self.token = session.liveliness().declare_token(self.keys.alive_worker(self.worker_id))
        self.episodes = session.declare_publisher(self.keys.episodes, congestion_control=BLOCK, reliability=RELIABLE)
        self.evaluations = session.declare_publisher(self.keys.eval, congestion_control=BLOCK, reliability=RELIABLE)

    # -- joining ---------------------------------------------------------------------------------

    def join(self) -> RunSpec:
        """Ask the teacher for the run until it answers; a refusal other than 'busy' is final."""
        deadline = time.monotonic() + self.join_timeout_s
        last_reason = "no teacher answered"
        while time.monotonic() < deadline:
            welcome = self._hello()
            if welcome is not None and welcome.accepted:
                spec = RunSpec.from_config(welcome.config)
                self.seq = max(self.seq, welcome.last_acked_seq + 1)
                self.joined = True
                log.info("joined run %s as %s", spec.run_id, self.worker_id)
                return spec
            if welcome is not None:
                last_reason = welcome.reason  # the previous worker's token may not have gone yet
            time.sleep(0.5)
        raise TimeoutError(f"could not join run {self.keys.run_id} within {self.join_timeout_s:.0f} s: {last_reason}")

    def _hello(self) -> Welcome | None:
        """One Hello; the Welcome, or None when no teacher answered. A final refusal raises."""
        hello = to_bytes(Hello(self.worker_id, self.keys.run_id, self.preset_name))
        for reply in self.zenoh.get(self.keys.hello, payload=hello, timeout=2.0):
            if reply.ok is None:
                reason = reply.err.payload.to_bytes().decode(errors="replace")
                raise WorkerRefused(f"teacher refused run {self.keys.run_id}: {reason}")
            try:
                welcome = from_bytes(reply.ok.payload.to_bytes(), "welcome", self.limits)
            except ProtocolError as error:  # e.g. a teacher speaking another protocol version
                raise WorkerRefused(f"cannot understand the teacher of run {self.keys.run_id}: {error}") from None
            if not welcome.accepted and "live worker" not in welcome.reason:
                raise WorkerRefused(welcome.reason)
            return welcome
        return None

    # -- what the Student calls ------------------------------------------------------------------

    def next_context(self) -> np.ndarray:
        """Block until the teacher has dealt a context (this is where the credit window can make us wait)."""
        while not self.contexts:
            self.poll(timeout=POLL_S)
        context_id, context, version = self.contexts.popleft()
        self.current = (context_id, version)
        return context

    def on_episode(self, context: np.ndarray, episode: Episode) -> None:
        assert self.current is not None, "an episode ended without a context"
        context_id, version = self.current
        message = EpisodeMessage.from_episode(self.keys.run_id, self.worker_id, self.seq, context_id, version, episode)
        payload = to_bytes(message)
        self.spool.put(self.seq, payload)
        self.unacked[self.seq] = _Unacked(payload, time.monotonic())
        self.episodes.put(payload)
        self.seq += 1
        self.poll(timeout=0.0)

    def on_evaluation(self, epoch: int, env_steps: int, result: EvaluationResult) -> None:
        message = EvaluationMessage(
            self.keys.run_id, self.worker_id, epoch, env_steps,
            result.discounted_returns, result.undiscounted_returns, result.successes,
        )
        payload = to_bytes(message)
        self.unacked_evals[epoch] = _Unacked(payload, time.monotonic())
        self.evaluations.put(payload)
        self.checkpoint()

    # -- the inbox -------------------------------------------------------------------------------

    def poll(self, timeout: float) -> None:
        try:
            item = self.inbox.get(timeout=timeout) if timeout > 0 else self.inbox.get_nowait()
        except queue.Empty:
            item = None
        while item is not None:
            self._handle(*item)
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                item = None
        now = time.monotonic()
        for entries, publisher in ((self.unacked, self.episodes), (self.unacked_evals, self.evaluations)):
            for entry in entries.values():
                if now - entry.sent_at > RESEND_AFTER_S:
                    self._resend(entry, now, publisher)

    def _handle(self, kind: str, payload: Any) -> None:
        try:
            if kind == "contexts":
                batch = from_bytes(payload, "contexts", self.limits)
                if batch.run_id != self.keys.run_id:
                    self.foreign_contexts += 1
                    raise ProtocolError("contexts.run_id", f"{batch.run_id!r} is not this worker's run")
                for context, context_id, version in zip(batch.contexts, batch.context_ids, batch.distribution_versions):
                    if int(context_id) not in self.seen_context_ids:
                        self.seen_context_ids.add(int(context_id))
                        self.contexts.append((int(context_id), context.copy(), int(version)))
            elif kind == "ack":
                ack = from_bytes(payload, "ack", self.limits)
                for seq in ack.seqs.tolist():
                    if self.unacked.pop(seq, None) is not None:
                        self.acked_total += 1
                        self.spool.remove(seq)
                for epoch in ack.eval_epochs.tolist():
                    self.unacked_evals.pop(epoch, None)
            elif kind == "status":
                status = from_bytes(payload, "status", self.limits)
                if status.run_id == self.keys.run_id and status.failed:
                    raise WorkerRefused(f"run {self.keys.run_id} failed on the teacher: {status.failed}")
            elif kind == "teacher" and payload == zenoh.SampleKind.DELETE:
                self.teacher_lost = True
                log.warning("the teacher is gone; keeping %d unacknowledged episodes until it returns", len(self.unacked))
            elif kind == "teacher" and payload == zenoh.SampleKind.PUT and self.teacher_lost:
                self.teacher_lost = False
                log.warning("the teacher is back: joining again and resending %d episodes", len(self.unacked))
                if self.joined:
                    self.join()
                now = time.monotonic()
                for entry in self.unacked.values():
                    self._resend(entry, now, self.episodes)
                for entry in self.unacked_evals.values():
                    self._resend(entry, now, self.evaluations)
        except ProtocolError as error:
            log.warning("ignored a bad %s message from the teacher: %s", kind, error)

    def _resend(self, entry: _Unacked, now: float, publisher: Any) -> None:
        entry.sent_at = now
        publisher.put(entry.payload)

    # -- the whole run ---------------------------------------------------------------------------

    def run(self, ack_timeout_s: float = 60.0) -> RunSpec:
        """Join, continue from this worker's checkpoint if it has one for this run, train the run's
        epochs, checkpoint at every evaluation, and wait for the last acks."""
        spec = self.join()
        self.config_hash = config_hash(spec.to_config())
        self.student = Student(
            spec.resolved_preset(), spec.seed, self.next_context, self.on_episode, self.on_evaluation,
            total_epochs=spec.epochs,
        )
        self.resume_from_disk()
        self.student.train(spec.epochs)
        self.checkpoint()
        deadline = time.monotonic() + ack_timeout_s
        while (self.unacked or self.unacked_evals) and time.monotonic() < deadline:
            self.poll(timeout=POLL_S)
        self.write_summary()
        if self.unacked or self.unacked_evals:
            raise TimeoutError(
                f"{len(self.unacked)} episodes and {len(self.unacked_evals)} evaluations still unacknowledged "
                f"after {ack_timeout_s:.0f} s"
            )
        return spec

    def write_summary(self) -> None:
        """What this worker sent and had acknowledged, for the operator (and the delivery tests)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        summary = {
            "worker_id": self.worker_id,
            "episodes_sent": self.seq,
            "episodes_acked": self.acked_total,
            "unacked": sorted(self.unacked),
            "unacked_evaluations": sorted(self.unacked_evals),
            "contexts_received": len(self.seen_context_ids),
            "foreign_contexts": self.foreign_contexts,
            "env_steps": int(self.student.model.num_timesteps) if self.student else 0,
            "gradient_steps": int(self.student.model._n_updates) if self.student else 0,  # SB3's own count
        }
        (self.out_dir / f"summary-{self.worker_id}.json").write_text(json.dumps(summary, indent=2))

    def checkpoint(self) -> None:
        """The SB3 model after `epoch` epochs, then the state file naming it (each written whole and
        renamed), so a crash leaves either the old checkpoint or the new one."""
        epoch = self.student.epoch
        self.out_dir.mkdir(parents=True, exist_ok=True)
        model = self.out_dir / f"model-{epoch:05d}.zip"
        tmp = self.out_dir / "model.tmp.zip"
        self.student.model.save(tmp)
        os.replace(tmp, model)
        state = {"config_hash": self.config_hash, "worker_id": self.worker_id, "epoch": epoch, "model": model.name}
        (self.out_dir / "state.tmp.json").write_text(json.dumps(state))
        os.replace(self.out_dir / "state.tmp.json", self.out_dir / STATE)
        for old in self.out_dir.glob("model-*.zip"):
            if old != model:
                old.unlink()
        shutil.copyfile(model, self.out_dir / "model.zip")  # the latest, under a stable name

    def resume_from_disk(self) -> None:
        """After a crash: resend the spooled episodes the teacher has not acknowledged, and put the
        learner back to its last checkpoint (it rolls back; the teacher loses nothing)."""
        for seq, payload in self.spool.load():
            if seq < self.seq:  # acknowledged before the crash (Welcome.last_acked_seq)
                self.spool.remove(seq)
                continue
            self.unacked[seq] = _Unacked(payload, time.monotonic())
            self.episodes.put(payload)
            self.seq = seq + 1
        state_file = self.out_dir / STATE
        if not state_file.exists():
            return
        state = json.loads(state_file.read_text())
        if state["config_hash"] != self.config_hash or state["worker_id"] != self.worker_id:
            log.warning("%s belongs to another run or worker; starting the learner afresh", state_file)
            return
        self.student.restore(self.out_dir / state["model"], int(state["epoch"]))
        log.warning("resumed the learner at epoch %d; resent %d unacknowledged episodes", state["epoch"], len(self.unacked))

    def close(self) -> None:
        self.token.undeclare()
        for handle in self._handles:
            handle.undeclare()
