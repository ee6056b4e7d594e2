"""An off-policy learner's replay buffer on its own host, as plain arrays.

Without it a SAC run restarted on its host (a crash, the end of a session) goes on from its learner
checkpoint with an empty buffer, drawing its batches from the few transitions it has for a while: not
the run it was. With it the restored learner has every transition it had at that checkpoint.

Only the filled part is written, by `np.savez` (a zip whose CRCs catch a damaged file), and read back with
`allow_pickle=False`: nothing in the file is ever unpickled. The buffer never leaves its host (a full
reduced Stump Tracks run's is about 200 MB): a run that moves to another host starts with an empty one.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import ReplayBuffer

from protocol.durable import write_durably
from student_worker.learner_state import CheckpointRefused

ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def replay_buffer_of(model: BaseAlgorithm) -> ReplayBuffer | None:
    """The learner's replay buffer, None for an on-policy learner (PPO keeps only its rollout) or a buffer
    laid out otherwise than cpdrl's SAC builds it (next observations kept apart)."""
    buffer = getattr(model, "replay_buffer", None)
    return buffer if type(buffer) is ReplayBuffer and not buffer.optimize_memory_usage else None


def filled(buffer: ReplayBuffer) -> int:
    """How many transitions the buffer holds."""
    return buffer.buffer_size if buffer.full else buffer.pos


def save_replay_buffer(buffer: ReplayBuffer, path: Path) -> int:
    """Write the buffer's filled part to `path` whole and durably (protocol.durable); returns how many
    transitions it holds."""
    n = filled(buffer)
    write_durably(path, lambda f: np.savez(f, pos=np.int64(buffer.pos), full=np.bool_(buffer.full),
                                           **{name: getattr(buffer, name)[:n] for name in ARRAYS}))
    return n


def load_replay_buffer(buffer: ReplayBuffer, path: Path, transitions: int) -> None:
    """Fill `buffer` (built afresh from the run's preset) from `path`, which must hold `transitions`
    transitions of this buffer's shapes and dtypes. Raises CheckpointRefused, naming what is wrong,
    before changing the buffer."""
    try:
        with np.load(path, allow_pickle=False) as saved:
            arrays = {name: saved[name] for name in (*ARRAYS, "pos", "full")}
    except Exception as error:  # noqa: BLE001  (missing, torn, damaged, or not an npz of ours)
        raise CheckpointRefused(f"{path.name} is not a readable replay buffer ({type(error).__name__}: "
                                f"{str(error)[:200]})") from None
    pos, full = int(arrays.pop("pos")), bool(arrays.pop("full"))
    n = buffer.buffer_size if full else pos
    if n != transitions or not 0 <= pos < buffer.buffer_size:
        raise CheckpointRefused(f"{path.name}: pos {pos}, full {full} do not make the {transitions} transitions "
                                f"its checkpoint names in a buffer of {buffer.buffer_size}")
    for name, array in arrays.items():
        own = getattr(buffer, name)
        if array.shape != (n, *own.shape[1:]) or array.dtype != own.dtype:
            raise CheckpointRefused(f"{path.name}: {name} is {array.dtype} {array.shape}, this learner's is "
                                    f"{own.dtype} {(n, *own.shape[1:])}")
    for name, array in arrays.items():
        getattr(buffer, name)[:n] = array
    buffer.pos, buffer.full = pos, full
