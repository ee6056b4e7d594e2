"""The one durable file write of both sides: what a crash of the machine must not lose.

Killing a process loses nothing of what it wrote (the page cache survives); a power loss or a kernel
crash loses whatever was not fsynced, and a rename is durable only once its directory is fsynced too. So
a file that must survive is written to a temporary name, fsynced, renamed over the old one, and the
directory fsynced, in that order: after a crash the path holds either the old file whole or the new one
whole. It lives here because the teacher and the student both need it and neither may import the other.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

TMP_SUFFIX = ".tmp"


def write_durably(path: Path, fill: Callable[[BinaryIO], None]) -> None:
    """`fill` writes the new contents into an open file; afterwards `path` holds them, durably."""
    tmp = path.with_name(path.name + TMP_SUFFIX)
    with open(tmp, "wb") as f:
        fill(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write(path: Path, data: bytes) -> None:
    """`path` holds `data`, durably (write_durably of bytes in hand)."""
    write_durably(path, lambda f: f.write(data))
