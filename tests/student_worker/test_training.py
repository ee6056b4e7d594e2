"""The Student leaves no SB3 log folders in the temporary directory, through training and a restore."""
from __future__ import annotations

import tempfile
from dataclasses import replace

import numpy as np

from protocol.presets import POINT_MASS
from student_worker.training import Student

TINY = replace(POINT_MASS, ppo=replace(POINT_MASS.ppo, n_steps=128, batch_size=64, n_epochs=1), epoch_steps=128)


def test_training_and_restoring_create_no_sb3_folders(tmp_path, monkeypatch):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    rng = np.random.default_rng(0)
    student = Student(TINY, 0, lambda: TINY.context_space.uniform(1, rng)[0], lambda c, e: None, total_epochs=2)
    student.train(1)
    student.model.save(tmp_path / "model.zip")
    student.restore(tmp_path / "model.zip", epoch=1)
    student.train(2)
    assert student.model.num_timesteps == 256
    assert [p.name for p in scratch.iterdir() if p.name.startswith("SB3-")] == []
