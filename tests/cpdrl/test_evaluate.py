"""`cpdrl eval`: a saved student on its preset's evaluation contexts, reproducible under its seed."""
import json

import pytest

from cpdrl.evaluate import evaluate_run
from cpdrl.inprocess import run_in_process
from protocol.runspec import RunSpec


def test_eval_of_a_saved_student_is_reproducible(tmp_path):
    spec = RunSpec("pm-eval", "point_mass", "currot", 1, 1, ppo={"n_steps": 256, "batch_size": 64, "n_epochs": 1},
                   overrides={"eval_episodes": 3})
    _, _, student = run_in_process(spec.resolved_preset(), spec.method, spec.seed, spec.epochs)
    (tmp_path / "student").mkdir()
    (tmp_path / "student" / "learner.pt").write_bytes(student.learner_state())
    (tmp_path / "config.json").write_text(json.dumps({"config": spec.to_config()}))
    _, first = evaluate_run(tmp_path, episodes=6, seed=4)
    _, again = evaluate_run(tmp_path, episodes=6, seed=4)
    assert first.discounted_returns.shape == (6,)
    assert first.discounted_returns.tolist() == again.discounted_returns.tolist()
    _, default_size = evaluate_run(tmp_path, episodes=None, seed=4)
    assert default_size.discounted_returns.shape == (3,)


def test_eval_names_what_is_missing(tmp_path):
    with pytest.raises(SystemExit, match="config.json does not exist"):
        evaluate_run(tmp_path, episodes=None, seed=0)
