"""Stand-ins for what Zenoh hands the teacher's callbacks, for tests that drive TeacherService's loop by
putting items into its inbox themselves (so that they decide where a query sits among the messages)."""
from __future__ import annotations

from collections.abc import Callable


class Query:
    """Stands in for a zenoh.Query (a Hello, a LeaseRequest, a checkpoint piece): its payload, its key, and
    the answers given to it, each with what `note()` said at the moment of the reply."""

    def __init__(self, payload: bytes, key: str, note: Callable[[], object] = lambda: None) -> None:
        self.payload = _Payload(payload)
        self.key_expr = key
        self.note = note
        self.answers: list[bytes] = []
        self.notes: list[object] = []

    def reply(self, key: str, payload: bytes) -> None:
        self.answers.append(payload)
        self.notes.append(self.note())

    def __enter__(self) -> Query:
        return self

    def __exit__(self, *exc: object) -> None:
        return None


class _Payload:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data
