"""A run's wall time over every launch that trained it.

A job stopped (Ctrl-C, a session's end) and continued with `--resume` is a new launcher process, so its
own clock knows only the last part of a run. The launcher keeps the running total in the run directory,
and a resumed launch counts on from it: the record's wall time is the whole run's.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from teacher_service.run_store import atomic_write

WALL_FILE = "wall.json"  # in a run directory: {"wall_time_s": seconds so far, "launches": how many}


class WallClock:
    def __init__(self, run_dir: Path, earlier_s: float = 0.0, launches: int = 1) -> None:
        self.run_dir = run_dir
        self.earlier_s = earlier_s  # what earlier launches spent on the run
        self.launches = launches  # this one included
        self.started = time.monotonic()

    @classmethod
    def resumed(cls, run_dir: Path) -> WallClock:
        """Counting on from the run's WALL_FILE; from zero (one launch) where there is none. A file that
        cannot be read is reported and set aside rather than stopping the run over a statistic."""
        path = run_dir / WALL_FILE
        if not path.exists():
            return cls(run_dir)
        try:
            saved = json.loads(path.read_text())
            earlier, launches = saved["wall_time_s"], saved["launches"]
            if not isinstance(earlier, (int, float)) or isinstance(earlier, bool) or earlier < 0:
                raise ValueError(f"wall_time_s must be a number >= 0, got {earlier!r}")
            if not isinstance(launches, int) or isinstance(launches, bool) or launches < 1:
                raise ValueError(f"launches must be an integer >= 1, got {launches!r}")
        except (ValueError, KeyError, TypeError) as e:
            print(f"cpdrl: {path} unreadable ({e!r}); this run's wall time counts from this launch",
                  file=sys.stderr)
            return cls(run_dir)
        return cls(run_dir, float(earlier), launches + 1)

    def elapsed(self) -> float:
        return self.earlier_s + time.monotonic() - self.started

    def save(self) -> None:
        record = {"wall_time_s": round(self.elapsed(), 1), "launches": self.launches}
        atomic_write(self.run_dir / WALL_FILE, json.dumps(record).encode())
