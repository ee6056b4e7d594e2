"""The Student: when it evaluates, and that it leaves no SB3 log folders in the temporary directory."""
from __future__ import annotations

import tempfile
from dataclasses import replace

import numpy as np
import pytest
import torch

from protocol.presets import POINT_MASS
from student_worker.contextual import recording
from student_worker.training import Student

TINY = replace(POINT_MASS, ppo=replace(POINT_MASS.ppo, n_steps=128, batch_size=64, n_epochs=1), epoch_steps=128)


def test_training_and_restoring_create_no_sb3_folders(tmp_path, monkeypatch):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    rng = np.random.default_rng(0)
    student = Student(TINY, 0, recording(lambda: TINY.context_space.uniform(1, rng)[0], None, TINY.gamma),
                      total_epochs=2)
    student.train(1)
    student.restore(student.learner_state())
    student.train(2)
    assert student.model.num_timesteps == 256
    assert [p.name for p in scratch.iterdir() if p.name.startswith("SB3-")] == []


def test_point_mass_protocol_has_no_evaluation_after_the_last_epoch():
    point_mass = replace(TINY, eval_every=2, eval_episodes=2)
    rng = np.random.default_rng(0)
    epochs = []
    student = Student(point_mass, 0, recording(lambda: point_mass.context_space.uniform(1, rng)[0], None, TINY.gamma),
                      lambda epoch, steps, result: epochs.append(epoch), total_epochs=4)
    student.train(4)
    assert epochs == [0, 2]  # the paper's checkpoints 0, 5, ..., 195 of 200 epochs


def test_ppo_sees_time_limit_ends_as_terminal_unless_bootstrapping_is_switched_on():
    from student_worker.contextual import TruncationAsTermination

    rng = np.random.default_rng(0)
    for bootstrap, wrapped in ((False, True), (True, False)):
        preset = replace(TINY, ppo=replace(TINY.ppo, bootstrap_timeouts=bootstrap))
        student = Student(preset, 0, recording(lambda preset=preset: preset.context_space.uniform(1, rng)[0], None,
                                               TINY.gamma), total_epochs=1)
        assert isinstance(student.vec_env.envs[0], TruncationAsTermination) is wrapped


def test_value_signals_ride_with_each_episode_and_leave_learning_unchanged():
    """PLR's V(o_t): one per step at each episode's end, from the learner's value head, drawing no RNG."""
    def train(signals: tuple[str, ...]) -> tuple[list, Student]:
        rng, episodes = np.random.default_rng(0), []
        student = Student(TINY, 0, recording(lambda: TINY.context_space.uniform(1, rng)[0],
                                             lambda c, e: episodes.append(e), TINY.gamma),
                          total_epochs=1, signals=signals)
        student.train(1)
        return episodes, student

    with_values, student = train(("value",))
    without, plain = train(())
    assert with_values and all(e.signals["value"].shape == (e.length,) for e in with_values)
    assert all(np.isfinite(e.signals["value"]).all() for e in with_values) and not without[0].signals
    for a, b in zip(student.model.policy.parameters(), plain.model.policy.parameters()):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match=r"cannot provide the learner signals \['entropy'\]"):
        Student(TINY, 0, recording(lambda: np.zeros(2), None, TINY.gamma), total_epochs=1, signals=("entropy",))
