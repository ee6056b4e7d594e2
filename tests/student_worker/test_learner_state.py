"""Learner checkpoints as parameters only: a PPO and a SAC learner come back whole (modules, optimizers,
SAC's learned entropy coefficient, step counters) in a learner built afresh, and a crafted checkpoint is
refused without running anything it carries."""
from __future__ import annotations

import builtins
import io
import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from protocol.messages import digest
from protocol.presets import POINT_MASS, SPARSE_GOAL_REACHING
from student_worker.checkpoints import LEARNER, STATE, LearnerCheckpoints
from student_worker.contextual import recording
from student_worker.learner_state import CheckpointRefused, load_learner_bytes
from student_worker.training import Student

PPO_TINY = replace(POINT_MASS, ppo=replace(POINT_MASS.ppo, n_steps=128, batch_size=64, n_epochs=1), epoch_steps=128)
SAC_TINY = replace(SPARSE_GOAL_REACHING, epoch_steps=100, sac=replace(
    SPARSE_GOAL_REACHING.sac, ent_coef="auto", learning_starts=20, batch_size=16, hidden=(16, 16), train_freq=10))


def student(preset, seed=0, epochs=3) -> Student:
    rng = np.random.default_rng(seed)
    return Student(preset, seed, recording(lambda: preset.context_space.uniform(1, rng)[0], None, preset.gamma),
                   total_epochs=epochs)


def same_tensors(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same_tensors(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same_tensors(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("preset", [PPO_TINY, SAC_TINY], ids=["ppo", "sac"])
def test_a_trained_learner_comes_back_whole_in_a_fresh_one(preset):
    trained = student(preset)
    trained.train(2)
    fresh = student(preset, seed=5)  # another seed: every parameter differs until restored
    assert not same_tensors(fresh.model.get_parameters(), trained.model.get_parameters())
    fresh.restore(trained.learner_state())
    assert fresh.epoch == 2
    assert same_tensors(fresh.model.get_parameters(), trained.model.get_parameters())
    assert (fresh.model.num_timesteps, fresh.model._n_updates) == (trained.model.num_timesteps,
                                                                  trained.model._n_updates)
    if preset.learner == "sac":
        assert torch.equal(fresh.model.log_ent_coef, trained.model.log_ent_coef)
        assert not torch.equal(trained.model.log_ent_coef, torch.zeros(1))  # it was learned
        # the optimizer still steps the restored tensor itself (restored in place)
        assert fresh.model.ent_coef_optimizer.param_groups[0]["params"][0] is fresh.model.log_ent_coef
    fresh.train(3)
    assert fresh.model.num_timesteps == 3 * preset.epoch_steps


class Payload:
    """What a crafted checkpoint carries: unpickled, it would write `marker`."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return builtins.exec, (f"open({self.marker!r}, 'w').write('ran')",)


def crafted(marker, inner: bool) -> bytes:
    """A torch.save file whose unpickling runs code: the whole object, or one hidden in a valid-looking state."""
    state = ({"format": "cpdrl-learner-1", "algorithm": "PPO", "epoch": 1, "parameters": {"policy": Payload(marker)},
              "variables": {}, "counters": {}} if inner else Payload(marker))
    buffer = io.BytesIO()
    torch.save(state, buffer)
    return buffer.getvalue()


@pytest.mark.parametrize("inner", [False, True], ids=["whole", "inside"])
def test_a_crafted_checkpoint_is_refused_and_nothing_runs(tmp_path, inner):
    marker = tmp_path / "ran"
    learner = student(PPO_TINY)
    before = learner.learner_state()
    with pytest.raises(CheckpointRefused, match="not a parameters-only learner checkpoint"):
        load_learner_bytes(crafted(str(marker), inner), learner.model)
    assert not marker.exists()
    assert learner.learner_state() == before
    # The same file as this host's checkpoint, its digest matching: refused, the learner starts afresh.
    checkpoints = LearnerCheckpoints(tmp_path / "student", "hash", "w")
    checkpoints.save(learner)
    data = crafted(str(marker), inner)
    (tmp_path / "student" / LEARNER).write_bytes(data)
    state = json.loads((tmp_path / "student" / STATE).read_text())
    (tmp_path / "student" / STATE).write_text(json.dumps({**state, "sha256": digest(data)}))
    assert checkpoints.restore(student(PPO_TINY)) is False
    assert not marker.exists()


def test_a_checkpoint_of_another_learner_or_size_is_refused_before_loading():
    sac = student(SAC_TINY)
    ppo = student(PPO_TINY)
    with pytest.raises(CheckpointRefused, match="of a SAC learner, this run's is PPO"):
        ppo.restore(sac.learner_state())
    wider = student(replace(SAC_TINY, sac=replace(SAC_TINY.sac, hidden=(32, 16))))
    before = sac.learner_state()
    with pytest.raises(CheckpointRefused, match="does not fit this learner"):
        sac.restore(wider.learner_state())
    assert sac.learner_state() == before
    with pytest.raises(CheckpointRefused):
        ppo.restore(b"not a checkpoint")


def test_the_host_checkpoint_is_refused_when_damaged_or_not_this_workers(tmp_path):
    learner = student(PPO_TINY)
    learner.train(1)
    LearnerCheckpoints(tmp_path, "hash", "w").save(learner)
    assert LearnerCheckpoints(tmp_path, "hash", "other").restore(student(PPO_TINY)) is False
    assert LearnerCheckpoints(tmp_path, "other-hash", "w").restore(student(PPO_TINY)) is False
    restored = student(PPO_TINY)
    assert LearnerCheckpoints(tmp_path, "hash", "w").restore(restored) and restored.epoch == 1
    data = bytearray((tmp_path / LEARNER).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / LEARNER).write_bytes(bytes(data))
    assert LearnerCheckpoints(tmp_path, "hash", "w").restore(student(PPO_TINY)) is False
