"""The in-process trainer end to end, at a tiny budget."""
import numpy as np
import pytest

from cpdrl.inprocess import run_in_process
from protocol.presets import POINT_MASS


@pytest.mark.slow
def test_cp_drl_two_epochs_make_a_teacher_update():
    record, curriculum, student = run_in_process(POINT_MASS, "cp_drl", seed=1, epochs=2)
    assert student.model.num_timesteps == 2 * 4096
    assert curriculum.version >= 1 and len(record.updates) == curriculum.version
    assert record.evaluations[0]["epoch"] == 0  # the untrained policy is evaluated
    assert np.isfinite(record.updates[0]["cp_drl/causal_misalignment"])
    assert record.updates[0]["cp_drl/causal_misalignment"] > 0
    assert record.updates[0]["curriculum/w2_to_target"] > 0
    assert sum(e["length"] for e in record.episodes) <= 2 * 4096
