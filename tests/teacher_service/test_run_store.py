"""The teacher's run directory: durable logs, atomic checkpoints, and a resume that refuses a stranger."""
import pytest

from teacher_service.run_store import EpisodeLog, RunStore


def test_resuming_with_another_config_is_refused_by_name(tmp_path):
    store = RunStore(tmp_path, "run-1", {"seed": 1})
    store.save_checkpoint({"x": 1})
    store.close()
    with pytest.raises(ValueError, match="different config"):
        RunStore(tmp_path, "run-1", {"seed": 2}, resume=True)
    resumed = RunStore(tmp_path, "run-1", {"seed": 1}, resume=True)
    assert resumed.load_checkpoint() == {"x": 1}
    resumed.close()


def test_a_torn_last_record_is_cut_and_appending_goes_on(tmp_path):
    log_path = tmp_path / "episodes.log"
    log = EpisodeLog(log_path)
    for record in (b"one", b"two"):
        log.append(record)
    log.sync()
    log.close()
    with open(log_path, "ab") as f:
        f.write(b"\x10\x00\x00\x00par")  # a crash in the middle of the third append
    assert EpisodeLog.repair(log_path) == 2
    log = EpisodeLog(log_path)
    log.append(b"three")
    log.close()
    assert list(EpisodeLog.read(log_path)) == [b"one", b"two", b"three"]


def test_a_fresh_start_keeps_the_older_run_aside(tmp_path):
    RunStore(tmp_path, "run-1", {"seed": 1}).close()
    (tmp_path / "run-1" / "marker").write_text("old")
    RunStore(tmp_path, "run-1", {"seed": 1}).close()
    assert (tmp_path / "run-1.previous" / "marker").read_text() == "old"
    assert not (tmp_path / "run-1" / "marker").exists()
