"""A run's state in the types `torch.load(weights_only=True)` reads, and back, exactly.

A teacher checkpoint holds the curricula's numpy arrays, numpy scalars and RNG states, counters and
torch state dicts. Pickled as they are, loading the file would construct whatever classes it names: a
crafted checkpoint could run code. `to_plain` turns every numpy array into a tagged tensor of the same
dtype and bytes, every numpy scalar into a tagged Python number with its dtype, and dict subclasses
(Counter) into dicts, so that the file holds only tensors, numbers, strings, None, lists, tuples and
dicts; `from_plain` restores the very types, so a resumed state's digest (teacher_service.state_hash)
equals the saved one's.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

ARRAY, SCALAR = "__ndarray__", "__npscalar__"


def to_plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf" or value.dtype.byteorder == ">":
            raise TypeError(f"to_plain: cannot store an array of dtype {value.dtype}")
        return {ARRAY: torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, np.generic):
        return {SCALAR: value.dtype.str, "value": value.item()}
    if isinstance(value, dict):
        if ARRAY in value or SCALAR in value:
            raise TypeError(f"to_plain: a dict may not have the key {ARRAY!r} or {SCALAR!r}")
        return {key: to_plain(item) for key, item in value.items()}
    if type(value) in (list, tuple):  # not a subclass (a named tuple): it would come back as its class
        return type(value)(to_plain(item) for item in value)
    if isinstance(value, (torch.Tensor, bool, int, float, str, type(None))):
        return value
    raise TypeError(f"to_plain: cannot store a {type(value).__name__} in a checkpoint")


def from_plain(value: Any) -> Any:
    if isinstance(value, dict):
        if ARRAY in value:
            return value[ARRAY].numpy()
        if SCALAR in value:
            return np.dtype(value[SCALAR]).type(value["value"])
        return {key: from_plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(from_plain(item) for item in value)
    return value
