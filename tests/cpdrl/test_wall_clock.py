"""A run's wall time adds up over the launches that trained it (a job stopped and resumed)."""
import json

import pytest

from cpdrl.wall_clock import WALL_FILE, WallClock


def test_a_resumed_launch_counts_on_from_the_saved_time(tmp_path):
    (tmp_path / WALL_FILE).write_text(json.dumps({"wall_time_s": 3600.0, "launches": 2}))
    clock = WallClock.resumed(tmp_path)
    assert clock.launches == 3 and 3600.0 <= clock.elapsed() < 3660.0
    clock.save()
    saved = json.loads((tmp_path / WALL_FILE).read_text())
    assert saved["launches"] == 3 and saved["wall_time_s"] >= 3600.0
    assert not (tmp_path / f"{WALL_FILE}.tmp").exists()


def test_a_run_without_a_saved_time_starts_from_zero(tmp_path):
    clock = WallClock.resumed(tmp_path)
    assert clock.launches == 1 and clock.elapsed() < 60.0


@pytest.mark.parametrize(("saved", "field"), [
    ({"wall_time_s": -5.0, "launches": 1}, "wall_time_s"),
    ({"wall_time_s": "long", "launches": 1}, "wall_time_s"),
    ({"wall_time_s": 10.0, "launches": 0}, "launches"),
    ({"wall_time_s": 10.0}, "launches"),
])
def test_an_unreadable_saved_time_is_reported_and_set_aside(tmp_path, capsys, saved, field):
    (tmp_path / WALL_FILE).write_text(json.dumps(saved))
    clock = WallClock.resumed(tmp_path)
    assert clock.launches == 1 and clock.elapsed() < 60.0
    assert field in capsys.readouterr().err


def test_a_corrupt_file_is_reported_too(tmp_path, capsys):
    (tmp_path / WALL_FILE).write_text("{not json")
    assert WallClock.resumed(tmp_path).launches == 1
    assert WALL_FILE in capsys.readouterr().err
