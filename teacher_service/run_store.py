"""A run's directory on the teacher side: config, episode log, metrics, evaluations, checkpoints.

Everything that must survive a crash is written durably: the episode log is fsynced before an episode
is acknowledged, checkpoints are written to a temporary file, fsynced and renamed.
"""
from __future__ import annotations

import csv
import io
import json
import logging
import os
import shutil
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch
from torch.utils.tensorboard import SummaryWriter

from protocol.durable import atomic_write
from protocol.runspec import config_hash
from teacher_service.plain_state import from_plain, to_plain

_RECORD_HEADER = struct.Struct("<I")
CHECKPOINT_FORMAT = "cpdrl-teacher-1"
log = logging.getLogger("cpdrl.teacher")


class EpisodeLog:
    """Append-only, length-prefixed records; `sync()` makes everything appended so far durable."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = open(path, "ab")

    def append(self, record: bytes) -> None:
        self._file.write(_RECORD_HEADER.pack(len(record)) + record)

    def sync(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()

    @staticmethod
    def repair(path: Path) -> int:
        """Cut a torn last record (a crash mid-append) so that appending goes on cleanly; returns the
        number of complete records."""
        count, end = 0, 0
        for record in EpisodeLog.read(path):
            count += 1
            end += _RECORD_HEADER.size + len(record)
        if path.exists() and path.stat().st_size > end:
            log.warning("%s: cutting a torn last record (%d bytes)", path, path.stat().st_size - end)
            with open(path, "r+b") as f:
                f.truncate(end)
                os.fsync(f.fileno())
        return count

    @staticmethod
    def read(path: Path) -> Iterator[bytes]:
        """Every complete record; a torn last record (a crash mid-append) is ignored."""
        data = path.read_bytes() if path.exists() else b""
        offset = 0
        while offset + _RECORD_HEADER.size <= len(data):
            (size,) = _RECORD_HEADER.unpack_from(data, offset)
            end = offset + _RECORD_HEADER.size + size
            if end > len(data):
                return
            yield data[offset + _RECORD_HEADER.size : end]
            offset = end


class CsvLog:
    """Rows of scalars; the header grows (the file is rewritten) if a later row brings new names."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        if path.exists():
            with open(path, newline="") as f:
                self.rows = list(csv.DictReader(f))
        self.fields: list[str] = list(self.rows[0].keys()) if self.rows else []

    def append(self, row: dict[str, Any]) -> None:
        self.extend([row])

    def extend(self, rows: list[dict[str, Any]]) -> None:
        if not rows:
            return
        self.rows += rows
        new = [k for row in rows for k in row if k not in self.fields]
        if new or not self.path.exists():
            self.fields += list(dict.fromkeys(new))
            self._rewrite()
        else:
            with open(self.path, "a", newline="") as f:
                csv.DictWriter(f, self.fields).writerows(rows)

    def sync(self) -> None:
        with open(self.path, "rb") as f:
            os.fsync(f.fileno())

    def keep(self, predicate: Callable[[dict[str, Any]], bool]) -> None:
        """Keep the rows the predicate accepts; a row torn by a crash (missing fields) is dropped."""
        kept = [row for row in self.rows if None not in row.values() and predicate(row)]
        if len(kept) != len(self.rows):
            self.rows = kept
            self._rewrite()

    def _rewrite(self) -> None:
        """The whole file again, through protocol.durable: a crash or a full disk midway leaves the previous
        file whole."""
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, self.fields)
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write(self.path, text.getvalue().encode())


class RunStore:
    """The files of one run under `root/<run_id>/`."""

    def __init__(self, root: Path, run_id: str, config: dict[str, Any], resume: bool = False) -> None:
        """A fresh run directory, or with `resume` the existing one, checked against the config hash."""
        self.dir = Path(root) / run_id
        self.config_hash = config_hash(config)
        self.checkpoint_path = self.dir / "checkpoints" / "teacher.pt"
        if resume:
            self._open(resume=True)
            return
        if self.dir.exists():
            # A fresh start never appends to an older run's logs; the older run is kept one generation.
            previous = self.dir.with_name(run_id + ".previous")
            shutil.rmtree(previous, ignore_errors=True)
            os.replace(self.dir, previous)
            log.warning("run %s: an earlier run directory was moved to %s", run_id, previous)
        (self.dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        atomic_write(
            self.dir / "config.json",
            json.dumps({"config": config, "config_hash": self.config_hash}, indent=2, sort_keys=True).encode(),
        )
        self._open(resume=False)

    def _open(self, resume: bool) -> None:
        if resume:
            recorded = (json.loads((self.dir / "config.json").read_text())["config_hash"]
                        if (self.dir / "config.json").exists() else None)
            if recorded != self.config_hash:
                raise ValueError(
                    f"{self.dir}: its config hash is {recorded}, this run's is {self.config_hash}: "
                    "refusing to resume a run with a different config"
                )
            EpisodeLog.repair(self.dir / "episodes.log")
        self.episodes = EpisodeLog(self.dir / "episodes.log")
        self.metrics = CsvLog(self.dir / "metrics.csv")
        self.evaluations = CsvLog(self.dir / "evaluations.csv")
        self.trace = CsvLog(self.dir / "trace.csv")
        self.particles = CsvLog(self.dir / "particles.csv")
        self.workers = CsvLog(self.dir / "workers.csv")  # every join: the worker, from which episode, moved or not
        # Made now, not at the first evaluation, where its start-up (~0.3 s) would stall the run.
        self._tensorboard = SummaryWriter(str(self.dir / "tensorboard"))

    def log_metrics(self, row: dict[str, Any]) -> None:
        """One row per distribution update (CSV); its numbers also go to TensorBoard by episode count."""
        self.metrics.append(row)
        writer = self._tensorboard
        for name, value in row.items():
            if name != "episodes" and isinstance(value, (int, float)):
                writer.add_scalar(name, value, row["episodes"])
        writer.flush()

    def log_evaluation(self, row: dict[str, Any]) -> None:
        """Durable on return: the worker forgets an evaluation once it is acknowledged."""
        self.evaluations.append(row)
        self.evaluations.sync()
        self._tensorboard.add_scalar("eval/return", row["return"], row["env_steps"])

    def save_checkpoint(self, state: dict[str, Any]) -> None:
        buffer = io.BytesIO()
        torch.save({"format": CHECKPOINT_FORMAT, "config_hash": self.config_hash, "state": to_plain(state)}, buffer)
        atomic_write(self.checkpoint_path, buffer.getvalue())

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The latest checkpoint, refused if it was written for another config; None if there is none. It
        is read with weights_only=True (teacher_service.plain_state): nothing in it is ever unpickled
        into an object, so a crafted file is refused instead of run."""
        if not self.checkpoint_path.exists():
            return None
        try:
            saved = torch.load(self.checkpoint_path, map_location="cpu", weights_only=True)
        except Exception as error:  # noqa: BLE001  (an UnpicklingError for a forbidden object, or a torn file)
            raise ValueError(f"{self.checkpoint_path}: not a checkpoint this teacher reads, refusing to resume "
                             f"from it ({type(error).__name__}: {str(error).splitlines()[0][:200]}); a checkpoint "
                             "written before cpdrl's protocol 5 resumes only with the cpdrl that wrote it") from None
        if not isinstance(saved, dict) or saved.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{self.checkpoint_path}: not a {CHECKPOINT_FORMAT} checkpoint; refusing to resume "
                             "from it")
        if saved["config_hash"] != self.config_hash:
            raise ValueError(f"{self.checkpoint_path}: written for another config; refusing to resume from it")
        return from_plain(saved["state"])

    def truncate_after(self, episodes: int) -> None:
        """Drop the CSV rows of episodes past a checkpoint: replaying the log writes them again."""
        self.trace.keep(lambda row: int(row["episode"]) < episodes)
        self.metrics.keep(lambda row: int(row["episodes"]) <= episodes)
        self.particles.keep(lambda row: int(row["episodes"]) <= episodes)

    def close(self) -> None:
        self.episodes.close()
        self._tensorboard.close()
