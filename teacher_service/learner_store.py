"""A run's learner checkpoint, kept by its teacher so that a worker on any host can resume the run's learner.

The teacher never looks inside: it stores the bytes a piece at a time (protocol CheckpointChunk, from the
run's current worker only), checks the whole against its size and SHA-256, and makes it durable (fsynced,
renamed over the previous one) before it acknowledges the last piece; a worker loads it as parameters
only (student_worker.learner_state). Until then the previous checkpoint stands. No Zenoh here: files only.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from protocol.durable import atomic_write
from protocol.messages import CHECKPOINT_CHUNK_BYTES, CheckpointAck, CheckpointChunk, CheckpointRequest

DIRECTORY = "learner"  # in the run directory
CHECKPOINT, META, INCOMING = "checkpoint.pt", "checkpoint.json", "incoming.part"


@dataclass
class _Upload:
    worker_id: str
    epoch: int
    count: int
    total_bytes: int
    sha256: str
    file: BinaryIO
    next_index: int = 1
    hasher: Any = field(default_factory=hashlib.sha256)


class LearnerStore:
    def __init__(self, run_dir: Path) -> None:
        self.dir = Path(run_dir) / DIRECTORY
        self.meta: dict[str, Any] | None = None  # epoch, sha256, total_bytes, worker_id of the stored one
        meta = self.dir / META
        if meta.exists() and (self.dir / CHECKPOINT).exists():
            self.meta = json.loads(meta.read_text())
        self._upload: _Upload | None = None
        self.received = 0  # whole checkpoints stored by this teacher

    def receive(self, chunk: CheckpointChunk, current_worker: str | None) -> CheckpointAck:
        """Store one piece of an upload; the ack says it is written (with the last piece: the whole is
        durable), or why it was refused (nothing stored changes then)."""
        def refuse(refusal: str, reason: str) -> CheckpointAck:
            return CheckpointAck(chunk.run_id, chunk.epoch, chunk.index, refusal, reason[:200])

        if chunk.count == 0:
            return refuse("bad_checkpoint", "an upload has at least one piece")
        if chunk.worker_id != current_worker:
            return refuse("not_the_runs_worker", f"{chunk.worker_id} is not run {chunk.run_id}'s current worker")
        if self.meta is not None and chunk.epoch < self.meta["epoch"]:
            return refuse("stale", f"epoch {chunk.epoch} is older than the stored checkpoint's {self.meta['epoch']}")
        upload = self._upload
        if chunk.index == 0:
            self._start(chunk)
        elif upload is None or (upload.worker_id, upload.epoch, upload.sha256, upload.count) != (
                chunk.worker_id, chunk.epoch, chunk.sha256, chunk.count) or chunk.index != upload.next_index:
            expected = f"piece {upload.next_index} of its upload" if upload is not None else "piece 0 first"
            return refuse("out_of_order", f"piece {chunk.index} of epoch {chunk.epoch} where {expected} is due")
        else:
            upload.file.write(chunk.data)
            upload.hasher.update(chunk.data)
            upload.next_index += 1
        if chunk.index == chunk.count - 1:
            return self._finish(chunk, refuse)
        return CheckpointAck(chunk.run_id, chunk.epoch, chunk.index, "", "")

    def _start(self, chunk: CheckpointChunk) -> None:
        self._drop_upload()
        self.dir.mkdir(parents=True, exist_ok=True)
        upload = _Upload(chunk.worker_id, chunk.epoch, chunk.count, chunk.total_bytes, chunk.sha256,
                         open(self.dir / INCOMING, "wb"))
        upload.file.write(chunk.data)
        upload.hasher.update(chunk.data)
        self._upload = upload

    def _finish(self, chunk: CheckpointChunk, refuse: Any) -> CheckpointAck:
        upload = self._upload
        assert upload is not None
        upload.file.flush()
        os.fsync(upload.file.fileno())
        size = upload.file.tell()
        self._drop_upload(keep_file=True)
        if size != upload.total_bytes or upload.hasher.hexdigest() != upload.sha256:
            (self.dir / INCOMING).unlink(missing_ok=True)
            return refuse("bad_checkpoint", f"the pieces make {size} bytes with another digest than announced")
        os.replace(self.dir / INCOMING, self.dir / CHECKPOINT)
        meta = {"epoch": upload.epoch, "sha256": upload.sha256, "total_bytes": size, "worker_id": upload.worker_id}
        atomic_write(self.dir / META, json.dumps(meta).encode())  # also fsyncs the directory (the rename)
        self.meta = meta
        self.received += 1
        return CheckpointAck(chunk.run_id, chunk.epoch, chunk.index, "", "")

    def _drop_upload(self, keep_file: bool = False) -> None:
        if self._upload is not None:
            self._upload.file.close()
            self._upload = None
            if not keep_file:
                (self.dir / INCOMING).unlink(missing_ok=True)

    def piece(self, request: CheckpointRequest) -> CheckpointChunk | None:
        """The requested piece of the stored checkpoint (count 0 when there is none); None for an index
        past its end."""
        meta, run_id, index = self.meta, request.run_id, request.index
        if meta is None:
            return CheckpointChunk(run_id, request.worker_id, 0, 0, 0, 0, "0" * 64, b"") if index == 0 else None
        count = -(-meta["total_bytes"] // CHECKPOINT_CHUNK_BYTES)
        if index >= count:
            return None
        with open(self.dir / CHECKPOINT, "rb") as f:
            f.seek(index * CHECKPOINT_CHUNK_BYTES)
            data = f.read(CHECKPOINT_CHUNK_BYTES)
        return CheckpointChunk(run_id, meta["worker_id"], meta["epoch"], index, count, meta["total_bytes"],
                               meta["sha256"], data)

    def close(self) -> None:
        self._drop_upload()
