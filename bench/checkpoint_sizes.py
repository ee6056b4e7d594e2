"""How large a learner checkpoint is (what a worker sends its teacher at every evaluation, so that a run
can move to another host), and how large the replay buffer is that a moved SAC run does not carry and
that a SAC worker writes on its own host beside each checkpoint.

    python bench/checkpoint_sizes.py     # writes bench/results/checkpoint_sizes.json (under a minute)

For each preset's learner (its networks as the preset sizes them): the bytes of
student_worker.learner_state after a few gradient steps (so that Adam's moment estimates are in it, as in
every real checkpoint), the pieces it travels in (protocol.messages.CHECKPOINT_CHUNK_BYTES), the time to
write and to load it here, and for SAC the replay buffer a full-length run fills (the preset's epochs ×
epoch_steps transitions, capped at buffer_size), as SB3 allocates it, and the time to write that buffer
full to a file here and to load it back (student_worker.replay_state), with the file's size.
"""
from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from teacher_cost import machine, write

from protocol.messages import CHECKPOINT_CHUNK_BYTES
from protocol.presets import get_preset
from student_worker.contextual import recording
from student_worker.replay_state import ARRAYS, load_replay_buffer, save_replay_buffer
from student_worker.training import Student

PRESETS = ("point_mass", "stump_tracks_trivial", "sparse_goal_reaching")


def trainable(name: str):
    """The preset with a short epoch and start (its networks unchanged): a few gradient steps, quickly."""
    preset = get_preset(name)
    if preset.learner == "ppo":
        return replace(preset, epoch_steps=256, ppo=replace(preset.ppo, n_steps=256, batch_size=64, n_epochs=1))
    return replace(preset, epoch_steps=200, sac=replace(preset.sac, learning_starts=100, batch_size=64,
                                                         train_freq=10))


def student(preset, epochs: int) -> Student:
    rng = np.random.default_rng(0)
    return Student(preset, 0, recording(lambda: preset.context_space.uniform(1, rng)[0], None, preset.gamma),
                   total_epochs=epochs)


def measure(name: str) -> dict[str, Any]:
    preset = trainable(name)
    learner = student(preset, epochs=1)
    learner.train(1)
    started = time.perf_counter()
    data = learner.learner_state()
    write_s = time.perf_counter() - started
    fresh = student(preset, epochs=1)
    started = time.perf_counter()
    fresh.restore(data)
    load_s = time.perf_counter() - started
    result = {
        "learner": preset.learner,
        "parameters": int(sum(p.numel() for p in learner.model.policy.parameters())),
        "checkpoint_bytes": len(data),
        "pieces": -(-len(data) // CHECKPOINT_CHUNK_BYTES),
        "write_s": round(write_s, 4),
        "load_s": round(load_s, 4),
    }
    if preset.learner == "sac":
        full = get_preset(name)
        transitions = min(full.sac.buffer_size, full.epochs * full.epoch_steps)
        buffer = student(replace(preset, sac=replace(preset.sac, buffer_size=full.sac.buffer_size)),
                         epochs=transitions // preset.epoch_steps).model.replay_buffer
        result["replay_buffer_transitions"] = int(buffer.buffer_size)
        result["replay_buffer_bytes"] = int(sum(getattr(buffer, a).nbytes for a in ARRAYS))
        result.update(replay_file(buffer))
    return result


def replay_file(buffer) -> dict[str, Any]:
    """Write the buffer as full and load it into a copy of itself, each timed, in a temporary directory."""
    buffer.full, buffer.pos = True, 0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "replay.npz"
        started = time.perf_counter()
        transitions = save_replay_buffer(buffer, path)
        write_s = time.perf_counter() - started
        buffer.full = False  # as a fresh buffer is; load_replay_buffer fills it again
        started = time.perf_counter()
        load_replay_buffer(buffer, path, transitions)
        load_s = time.perf_counter() - started
        return {"replay_file_bytes": path.stat().st_size, "replay_write_s": round(write_s, 3),
                "replay_load_s": round(load_s, 3)}


def main() -> None:
    results = {"machine": machine(), "chunk_bytes": CHECKPOINT_CHUNK_BYTES, "presets": {}}
    for name in PRESETS:
        results["presets"][name] = measure(name)
        print(name, results["presets"][name], flush=True)
    print("wrote", write("checkpoint_sizes.json", results))


if __name__ == "__main__":
    main()
