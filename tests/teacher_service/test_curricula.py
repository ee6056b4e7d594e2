"""The registry of curricula: one entry per name, each built from its module with checked switches."""
import pytest

from protocol.presets import PRESETS
from teacher_service.curricula import CURRICULA, make_curriculum, register
from teacher_service.curricula.switches import Switches


@pytest.mark.parametrize("name", sorted(CURRICULA))
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_registered_curriculum_builds_on_every_preset(name, preset):
    curriculum = make_curriculum(name, PRESETS[preset], seed=1)
    assert PRESETS[preset].context_space.contains(curriculum.sample(0)[None]).all()


def test_a_factory_gets_checked_switches_and_an_unknown_name_lists_the_offered_ones():
    curriculum = make_curriculum("currot", PRESETS["point_mass"], seed=1, delta=2)
    assert curriculum.settings.delta == 2.0
    with pytest.raises(ValueError, match="curriculum.currot.n_update must be at least 1"):
        make_curriculum("currot", PRESETS["point_mass"], seed=1, n_update=0)
    with pytest.raises(ValueError, match=r"unknown curriculum 'plr'; known: cp_drl, currot, default, random$"):
        make_curriculum("plr", PRESETS["point_mass"], seed=1)


def test_a_name_is_registered_once():
    with pytest.raises(ValueError, match="registered twice"):
        register("currot", Switches, "teacher_service.curricula.baselines:make_random")
