"""The durable write (protocol.durable). Killing a process loses no page cache, so no crash test can show a
missing fsync: the order of the calls is checked instead (write, fsync the file, rename, fsync the
directory), with os.fsync and os.replace recorded (tests/student_worker/test_durable_writers.py does the
same for the worker's writers)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from protocol.durable import atomic_write


def recorded_calls(monkeypatch: pytest.MonkeyPatch) -> list[tuple]:
    """From now on, every os.fsync (what it syncs: a file with its size then, or a directory) and every
    os.replace (source and target names), in order, each then done for real."""
    calls: list[tuple] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        path = Path(os.readlink(f"/proc/self/fd/{fd}"))
        calls.append(("fsync_dir", path.name) if path.is_dir() else ("fsync", path.name, os.fstat(fd).st_size))
        real_fsync(fd)

    def replace(src, dst) -> None:
        calls.append(("replace", Path(src).name, Path(dst).name))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return calls


def durable_sequence(path: Path) -> list[tuple]:
    """The calls of one durable write of `path`, as it now stands on disk."""
    return [("fsync", path.name + ".tmp", path.stat().st_size), ("replace", path.name + ".tmp", path.name),
            ("fsync_dir", path.parent.name)]


def test_the_file_is_written_and_fsynced_then_renamed_then_its_directory_fsynced(tmp_path, monkeypatch):
    target = tmp_path / "record.json"
    target.write_bytes(b"old")
    calls = recorded_calls(monkeypatch)
    atomic_write(target, b"the new contents")
    assert target.read_bytes() == b"the new contents" and not (tmp_path / "record.json.tmp").exists()
    assert calls == durable_sequence(target)
    assert calls[0][2] == len(b"the new contents")  # written whole before its fsync
