"""A run's wall time adds up over the processes that timed it (a job resumed, a teacher started again)."""
import json

import pytest

from teacher_service.wall_clock import (
    SAVE_EVERY_S,
    SAVE_EVERY_VARIABLE,
    WALL_FILE,
    WallClock,
    save_period,
    save_wall,
    saved_wall,
)


def test_a_resumed_launch_counts_on_from_the_saved_time(tmp_path):
    save_wall(tmp_path, 3600.04, 2)
    assert saved_wall(tmp_path) == (3600.0, 2)
    clock = WallClock.resumed(tmp_path)
    assert clock.launches == 3 and 3600.0 <= clock.elapsed() < 3660.0
    clock.save()
    saved = json.loads((tmp_path / WALL_FILE).read_text())
    assert saved["launches"] == 3 and saved["wall_time_s"] >= 3600.0
    assert not (tmp_path / f"{WALL_FILE}.tmp").exists()


def test_a_run_without_a_saved_time_starts_from_zero(tmp_path):
    assert saved_wall(tmp_path) == (0.0, 0)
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
    assert saved_wall(tmp_path) == (0.0, 0)
    assert field in capsys.readouterr().err


def test_a_corrupt_file_is_reported_too(tmp_path, capsys):
    (tmp_path / WALL_FILE).write_text("{not json")
    assert WallClock.resumed(tmp_path).launches == 1
    assert WALL_FILE in capsys.readouterr().err


def test_the_save_period_is_ten_seconds_unless_the_environment_gives_a_positive_one():
    assert save_period({}) == SAVE_EVERY_S == 10.0
    assert save_period({SAVE_EVERY_VARIABLE: " 0.5 "}) == 0.5
    for bad in ("0", "-1", "soon", "inf", "nan"):
        with pytest.raises(ValueError, match=f"{SAVE_EVERY_VARIABLE}='{bad}': give a positive number of seconds"):
            save_period({SAVE_EVERY_VARIABLE: bad})
