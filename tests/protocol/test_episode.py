"""Episode.performance: which return a curriculum ranks an episode by."""
from __future__ import annotations

import numpy as np
import pytest

from protocol.episode import RETURN_KINDS, Episode


def episode(success: bool) -> Episode:
    rewards = np.array([-1.0, -1.0, 0.0 if success else -1.0], np.float32)
    return Episode(context=np.zeros(3), states=np.zeros((3, 2), np.float32), actions=np.zeros((3, 2), np.float32),
                   rewards=rewards, next_states=np.zeros((3, 2), np.float32), dones=np.array([False, False, success]),
                   discounted_return=-1.5, undiscounted_return=float(rewards.sum()), success=success)


def test_discounted_and_undiscounted_are_the_recorded_returns():
    assert episode(True).performance("discounted") == -1.5
    assert episode(True).performance("undiscounted") == -2.0
    assert episode(False).performance("undiscounted") == -3.0


def test_success_is_one_for_a_success_and_zero_otherwise():
    assert episode(True).performance("success") == 1.0
    assert episode(False).performance("success") == 0.0
    assert type(episode(True).performance("success")) is float


def test_an_unknown_kind_is_refused_naming_the_known_ones():
    assert RETURN_KINDS == ("discounted", "undiscounted", "success")
    with pytest.raises(ValueError, match="'discounted', 'undiscounted', 'success'.*'shaped'"):
        episode(True).performance("shaped")
