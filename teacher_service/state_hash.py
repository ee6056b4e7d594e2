"""A stable digest of a curriculum's whole state: equal digests mean bit-identical states."""
from __future__ import annotations

import hashlib
import struct
from typing import Any

import numpy as np
import torch


def state_digest(state: Any) -> str:
    """SHA-256 over a canonical walk of nested dicts/lists of arrays, tensors and scalars."""
    h = hashlib.sha256()
    _feed(h, state)
    return h.hexdigest()


def _feed(h: hashlib._Hash, value: Any) -> None:
    if isinstance(value, dict):
        h.update(b"{")
        for key in sorted(value, key=str):
            h.update(str(key).encode() + b":")
            _feed(h, value[key])
        h.update(b"}")
    elif isinstance(value, (list, tuple)):
        h.update(b"[")
        for item in value:
            _feed(h, item)
        h.update(b"]")
    elif isinstance(value, torch.Tensor):
        _feed(h, value.detach().cpu().contiguous().numpy())
    elif isinstance(value, np.ndarray):
        h.update(f"a{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, float):
        h.update(b"f" + struct.pack("<d", value))
    elif isinstance(value, (bool, int, str, type(None), np.generic)):
        h.update(f"{type(value).__name__}{value!r}".encode())
    else:
        raise TypeError(f"state_digest: cannot hash a {type(value).__name__}")
