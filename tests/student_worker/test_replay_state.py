"""A SAC learner's replay buffer on its host: it comes back whole with the learner's checkpoint (filled or
wrapped around), the file a crash may leave half-done is never the one loaded, and a damaged or crafted
buffer is refused by name while the learner itself is still restored."""
from __future__ import annotations

import json
import logging
from dataclasses import replace

import numpy as np
import pytest

from student_worker.checkpoints import STATE, LearnerCheckpoints
from student_worker.learner_state import CheckpointRefused
from student_worker.replay_state import ARRAYS, filled, load_replay_buffer, replay_buffer_of, save_replay_buffer
from tests.student_worker.test_learner_state import PPO_TINY, SAC_TINY, student

SAC_SMALL_BUFFER = replace(SAC_TINY, sac=replace(SAC_TINY.sac, buffer_size=150))  # wraps within 2 epochs


def same_buffers(a, b) -> bool:
    n = filled(a)
    return (a.pos, a.full) == (b.pos, b.full) and all(
        np.array_equal(getattr(a, name)[:n], getattr(b, name)[:n]) for name in ARRAYS)


@pytest.mark.parametrize("preset", [SAC_TINY, SAC_SMALL_BUFFER], ids=["filling", "wrapped"])
def test_a_restored_sac_learner_has_the_transitions_it_had(tmp_path, preset):
    trained = student(preset)
    trained.train(2)
    buffer = replay_buffer_of(trained.model)
    assert buffer.full == (preset is SAC_SMALL_BUFFER) and filled(buffer) == min(200, buffer.buffer_size)
    LearnerCheckpoints(tmp_path, "hash", "w").save(trained)
    fresh = student(preset, seed=5)
    assert filled(replay_buffer_of(fresh.model)) == 0
    assert LearnerCheckpoints(tmp_path, "hash", "w").restore(fresh)
    assert same_buffers(replay_buffer_of(fresh.model), buffer)
    fresh.train(3)  # and it learns on from them
    assert fresh.model.num_timesteps == 300


def test_only_the_buffer_the_state_names_is_loaded_and_kept(tmp_path):
    learner = student(SAC_TINY)
    checkpoints = LearnerCheckpoints(tmp_path, "hash", "w")
    learner.train(1)
    checkpoints.save(learner)
    learner.train(2)
    checkpoints.save(learner)
    assert sorted(p.name for p in tmp_path.glob("replay-*")) == ["replay-2.npz"]
    assert json.loads((tmp_path / STATE).read_text())["replay_buffer"] == {"file": "replay-2.npz", "transitions": 200}
    learner.train(3)
    save_replay_buffer(replay_buffer_of(learner.model), tmp_path / "replay-3.npz")  # a crash before the state
    restored = student(SAC_TINY)
    assert checkpoints.restore(restored) and restored.epoch == 2
    assert filled(replay_buffer_of(restored.model)) == 200


def test_an_on_policy_learner_writes_no_buffer(tmp_path):
    learner = student(PPO_TINY)
    learner.train(1)
    LearnerCheckpoints(tmp_path, "hash", "w").save(learner)
    assert replay_buffer_of(learner.model) is None and not list(tmp_path.glob("replay-*"))
    assert "replay_buffer" not in json.loads((tmp_path / STATE).read_text())


def test_a_damaged_buffer_is_refused_and_the_learner_still_comes_back(tmp_path, caplog):
    learner = student(SAC_TINY)
    learner.train(1)
    LearnerCheckpoints(tmp_path, "hash", "w").save(learner)
    path = tmp_path / "replay-1.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    restored = student(SAC_TINY, seed=5)
    with caplog.at_level(logging.WARNING, logger="cpdrl.worker"):
        assert LearnerCheckpoints(tmp_path, "hash", "w").restore(restored) and restored.epoch == 1
    assert "replay buffer refused (replay-1.npz is not a readable replay buffer" in caplog.text
    assert filled(replay_buffer_of(restored.model)) == 0


def test_a_buffer_not_matching_its_checkpoint_or_learner_is_refused_by_name(tmp_path):
    learner = student(SAC_TINY)
    learner.train(1)
    buffer = replay_buffer_of(learner.model)
    path = tmp_path / "replay.npz"
    save_replay_buffer(buffer, path)
    target = replay_buffer_of(student(SAC_TINY).model)
    with pytest.raises(CheckpointRefused, match="do not make the 99 transitions"):
        load_replay_buffer(target, path, 99)
    arrays = {name: getattr(buffer, name)[:100] for name in ARRAYS}
    for name, wrong in [("actions", arrays["actions"][:, :, :1]), ("rewards", arrays["rewards"].astype(np.float64))]:
        np.savez(path, pos=np.int64(100), full=np.bool_(False), **{**arrays, name: wrong})
        with pytest.raises(CheckpointRefused, match=f"{name} is "):
            load_replay_buffer(target, path, 100)
    np.savez(path, pos=np.int64(100), full=np.bool_(False), **{**arrays, "dones": np.array([object()] * 100)})
    with pytest.raises(CheckpointRefused, match="not a readable replay buffer"):  # never unpickled
        load_replay_buffer(target, path, 100)
    assert filled(target) == 0 and not target.observations.any()
