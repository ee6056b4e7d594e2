"""The teacher's copy of a run's learner checkpoint: stored piece by piece from the run's current worker
only, durable and whole before the last piece is acknowledged, never replaced by a partial, damaged or
older upload, and served back piece by piece."""
from __future__ import annotations

import hashlib

from protocol.messages import CHECKPOINT_CHUNK_BYTES, CheckpointChunk, CheckpointRequest
from teacher_service.learner_store import CHECKPOINT, INCOMING, LearnerStore

DATA = bytes(range(256)) * (2 * CHECKPOINT_CHUNK_BYTES // 256) + b"end"  # three pieces


def pieces(data: bytes = DATA, epoch: int = 5, worker: str = "w1", digest: str | None = None) -> list[CheckpointChunk]:
    return CheckpointChunk.pieces("run", worker, epoch, data, digest or hashlib.sha256(data).hexdigest())


def upload(store: LearnerStore, chunks: list[CheckpointChunk], worker: str = "w1") -> list[str]:
    return [store.receive(chunk, worker).refusal for chunk in chunks]


def fetch(store: LearnerStore) -> bytes:
    first = store.piece(CheckpointRequest("run", "w2", 0))
    rest = [store.piece(CheckpointRequest("run", "w2", i)) for i in range(1, first.count)]
    return first.data + b"".join(piece.data for piece in rest)


def test_a_checkpoint_is_stored_whole_and_served_back(tmp_path):
    store = LearnerStore(tmp_path)
    none = store.piece(CheckpointRequest("run", "w2", 0))
    assert (none.count, none.data, none.worker_id) == (0, b"", "w2")
    chunks = pieces()
    assert upload(store, chunks[:2]) == ["", ""]
    assert not (tmp_path / "learner" / CHECKPOINT).exists()  # nothing stands until the last piece
    assert upload(store, chunks[2:]) == [""]
    assert (tmp_path / "learner" / CHECKPOINT).read_bytes() == DATA and not (tmp_path / "learner" / INCOMING).exists()
    first = store.piece(CheckpointRequest("run", "w2", 0))
    assert (first.epoch, first.worker_id, first.count) == (5, "w1", 3)
    assert fetch(store) == DATA
    assert store.piece(CheckpointRequest("run", "w2", 3)) is None
    again = LearnerStore(tmp_path)  # a restarted teacher serves what was stored
    assert fetch(again) == DATA and again.meta["epoch"] == 5


def test_only_the_runs_worker_stores_and_never_an_older_epoch(tmp_path):
    store = LearnerStore(tmp_path)
    upload(store, pieces(epoch=5))
    assert upload(store, pieces(epoch=9, worker="w9"), worker="w1")[0] == "not_the_runs_worker"
    assert upload(store, pieces(epoch=4))[0] == "stale"
    newer = DATA[::-1]
    assert upload(store, pieces(newer, epoch=5)) == ["", "", ""]  # the same epoch again (a restart) replaces it
    assert fetch(store) == newer


def test_a_partial_out_of_order_or_damaged_upload_leaves_the_stored_one(tmp_path):
    store = LearnerStore(tmp_path)
    upload(store, pieces(epoch=1))
    newer = pieces(DATA[::-1], epoch=2)
    assert upload(store, [newer[0], newer[2]]) == ["", "out_of_order"]
    assert upload(store, [newer[1]] + newer[1:2]) == ["", "out_of_order"]  # a piece twice
    assert upload(store, pieces(epoch=3)[1:2]) == ["out_of_order"]  # no piece 0 first
    assert upload(store, pieces(epoch=2, digest="ab" * 32)) == ["", "", "bad_checkpoint"]
    assert fetch(store) == DATA and store.meta["epoch"] == 1
    assert not (tmp_path / "learner" / INCOMING).exists()
    assert upload(store, newer) == ["", "", ""]  # a fresh piece 0 starts over
    assert fetch(store) == DATA[::-1]
