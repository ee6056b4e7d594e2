"""Episodes sent and not yet acknowledged, one file each, so a restarted worker can send them again."""
from __future__ import annotations

import os
from pathlib import Path


class Spool:
    """Written without fsync: the files survive a crash of the process (the failure we guard
    against), not a power loss of the worker host."""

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
