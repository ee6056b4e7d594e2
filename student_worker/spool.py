"""Episodes sent and not yet acknowledged, one file each, so a restarted worker can send them again."""
from __future__ import annotations

from pathlib import Path

from protocol.durable import atomic_write


class Spool:
    """Each episode's file is written durably (protocol.durable) before it is sent: an episode the
    teacher has not acknowledged survives a crash of the worker's machine, not only of its process."""

    def __init__(self, path: Path) -> None:
        self.path = path  # created at the first put: on one host the teacher makes the run directory first

    def put(self, seq: int, payload: bytes) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        atomic_write(self.path / f"{seq:09d}.episode", payload)

    def remove(self, seq: int) -> None:
        (self.path / f"{seq:09d}.episode").unlink(missing_ok=True)

    def load(self) -> list[tuple[int, bytes]]:
        return [(int(p.stem), p.read_bytes()) for p in sorted(self.path.glob("*.episode"))]
