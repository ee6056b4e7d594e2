"""A run's wall time over every process that timed it, one after another.

A job stopped (Ctrl-C, a session's end) and continued with `--resume` is a new launcher, and a killed
teacher started again is a new teacher: each one's own clock knows only its part of a run. Whoever times
the run (the launcher for its local workers, the teacher for a pulling worker's run) keeps the running
total in the run directory, and the next one counts on from it, so a record's wall time is the whole run's.
"""
from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path

from protocol.durable import atomic_write

WALL_FILE = "wall.json"  # in a run directory: {"wall_time_s": seconds so far, "launches": how many timed it}
SAVE_EVERY_S = 10.0  # what a killed timer loses at most
SAVE_EVERY_VARIABLE = "CPDRL_WALL_SAVE_S"  # another period, in seconds, for a teacher started with it set


def save_period(environ: Mapping[str, str] = os.environ) -> float:
    """How often a teacher saves its runs' wall times: SAVE_EVERY_S, or the positive number of seconds
    CPDRL_WALL_SAVE_S gives (the tests of a killed teacher shorten it so that a short run is saved)."""
    text = environ.get(SAVE_EVERY_VARIABLE, "").strip()
    if not text:
        return SAVE_EVERY_S
    try:
        seconds = float(text)
    except ValueError:
        seconds = -1.0
    if not 0 < seconds < float("inf"):
        raise ValueError(f"{SAVE_EVERY_VARIABLE}={text!r}: give a positive number of seconds")
    return seconds


def saved_wall(run_dir: Path) -> tuple[float, int]:
    """(seconds, launches) that earlier timers spent on the run; (0.0, 0) where there is none. A file that
    cannot be read is reported and set aside rather than stopping a run over a statistic."""
    path = run_dir / WALL_FILE
    if not path.exists():
        return 0.0, 0
    try:
        saved = json.loads(path.read_text())
        seconds, launches = saved["wall_time_s"], saved["launches"]
        if not isinstance(seconds, (int, float)) or isinstance(seconds, bool) or seconds < 0:
            raise ValueError(f"wall_time_s must be a number >= 0, got {seconds!r}")
        if not isinstance(launches, int) or isinstance(launches, bool) or launches < 1:
            raise ValueError(f"launches must be an integer >= 1, got {launches!r}")
    except (ValueError, KeyError, TypeError) as e:
        print(f"cpdrl: {path} unreadable ({e!r}); this run's wall time counts from now", file=sys.stderr)
        return 0.0, 0
    return float(seconds), launches


def save_wall(run_dir: Path, seconds: float, launches: int) -> None:
    atomic_write(run_dir / WALL_FILE, json.dumps({"wall_time_s": round(seconds, 1), "launches": launches}).encode())


class WallClock:
    """The launcher's clock of one run: from its first worker of this launch, on top of earlier launches."""

    def __init__(self, run_dir: Path, earlier_s: float = 0.0, earlier_launches: int = 0) -> None:
        self.run_dir = run_dir
        self.earlier_s = earlier_s
        self.launches = earlier_launches + 1  # this one included
        self.started = time.monotonic()

    @classmethod
    def resumed(cls, run_dir: Path) -> WallClock:
        return cls(run_dir, *saved_wall(run_dir))

    def elapsed(self) -> float:
        return self.earlier_s + time.monotonic() - self.started

    def save(self) -> None:
        save_wall(self.run_dir, self.elapsed(), self.launches)
