"""The worker's three writers of what a crash of its machine must not lose: the spool (episodes not yet
acknowledged), the learner checkpoint and the replay buffer. Each goes through protocol.durable's write,
checked by the order of its os.fsync and os.replace calls."""
from __future__ import annotations

from student_worker.checkpoints import LEARNER, STATE, LearnerCheckpoints
from student_worker.spool import Spool
from tests.protocol.test_durable import durable_sequence, recorded_calls
from tests.student_worker.test_learner_state import SAC_TINY, student


def test_a_spooled_episode_is_durable_before_put_returns(tmp_path, monkeypatch):
    spool = Spool(tmp_path / "spool")
    calls = recorded_calls(monkeypatch)
    spool.put(7, b"an episode")
    assert calls == durable_sequence(tmp_path / "spool" / "000000007.episode")
    assert spool.load() == [(7, b"an episode")]


def test_a_learner_checkpoint_and_its_replay_buffer_are_written_durably_state_last(tmp_path, monkeypatch):
    learner = student(SAC_TINY)
    learner.train(1)
    calls = recorded_calls(monkeypatch)
    LearnerCheckpoints(tmp_path / "student", "hash", "w").save(learner)
    folder = tmp_path / "student"
    buffer = next(folder.glob("replay-*.npz"))
    # The learner, its buffer, then the state file that names them: a crash leaves the old state or the new.
    assert calls == [call for name in (LEARNER, buffer.name, STATE) for call in durable_sequence(folder / name)]
