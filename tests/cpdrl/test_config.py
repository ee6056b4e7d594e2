"""Job configuration: the embedded default is the shipped file; bad settings are named."""
from pathlib import Path

import pytest

from cpdrl.config import JobConfig, load_job
from protocol.runspec import RunSpec

ROOT = Path(__file__).resolve().parents[2]


def test_the_embedded_default_job_is_configs_point_mass_toml():
    assert load_job(None) == load_job(ROOT / "configs" / "point_mass.toml")


def test_command_line_overrides_and_run_expansion():
    job = load_job(None, {"methods": ["cp_drl", "random"], "seeds": [1, 2], "epochs": 200, "workers": None})
    runs = job.runs()
    assert [r.run_id for r in runs] == [
        "point_mass-cp_drl-s1", "point_mass-random-s1", "point_mass-cp_drl-s2", "point_mass-random-s2"
    ]
    assert all(r.epochs == 200 for r in runs) and job.workers == 2


@pytest.mark.parametrize(
    "data, message",
    [
        ({"methods": ["cp_drl", "curriculum_of_doom"]}, "curriculum_of_doom"),
        ({"seeds": [-1]}, "seeds"),
        ({"workers": 0}, "workers"),
        ({"epocs": 3}, "epocs"),
        ({"network": {"lissen": []}}, "lissen"),
        ({"curriculum": {"random": {"n_update": 3}}}, "random"),
    ],
)
def test_bad_job_settings_name_the_field(data, message):
    with pytest.raises(ValueError, match=message):
        JobConfig.from_dict(data)


def test_run_spec_round_trips_through_the_welcome_config():
    spec = RunSpec("pm-cp_drl-s3", "point_mass", "cp_drl", 3, 7, window=1, curriculum={"n_update": 20, "alignment": "reference"},
                   ppo={"n_steps": 512}, overrides={"eval_episodes": 10})
    assert RunSpec.from_config(spec.to_config()) == spec
    preset = spec.resolved_preset()
    assert preset.ppo.n_steps == 512 and preset.epoch_steps == 512 and preset.eval_episodes == 10


@pytest.mark.parametrize(
    "config, message",
    [
        ({"run_id": "x", "preset": "point_mass", "method": "cp_drl", "seed": 1}, "epochs"),
        ({"run_id": "x", "preset": "point_mass", "method": "cp_drl", "seed": 1, "epochs": 1, "color": "red"}, "color"),
        ({"run_id": "x", "preset": "point_mass", "method": "cp_drl", "seed": 1, "epochs": 1, "ppo.n_stepz": 3}, "n_stepz"),
        ({"run_id": "x/y", "preset": "point_mass", "method": "cp_drl", "seed": 1, "epochs": 1}, "run_id"),
        ({"run_id": "x", "preset": "moon", "method": "cp_drl", "seed": 1, "epochs": 1}, "moon"),
    ],
)
def test_bad_run_configs_are_refused_by_name(config, message):
    with pytest.raises((ValueError, KeyError), match=message):
        RunSpec.from_config(config)


def test_sac_presets_keep_their_epoch_and_take_sac_overrides():
    spec = RunSpec("st-1", "stump_tracks_trivial", "cp_drl", 1, 2, sac={"learning_starts": 100}, overrides={"epoch_steps": 500})
    preset = spec.resolved_preset()
    assert preset.epoch_steps == 500 and preset.sac.learning_starts == 100 and preset.learner == "sac"
    assert RunSpec("st-2", "stump_tracks_trivial", "cp_drl", 1, 2).resolved_preset().epoch_steps == 50_000
    assert RunSpec.from_config(spec.to_config()) == spec
    with pytest.raises(ValueError, match="ppo.n_steps"):
        RunSpec("pm", "point_mass", "cp_drl", 1, 2, overrides={"epoch_steps": 500}).resolved_preset()
    with pytest.raises(ValueError, match="sac.tau_x"):
        RunSpec("st-3", "stump_tracks_trivial", "cp_drl", 1, 2, sac={"tau_x": 1})


def test_every_shipped_config_loads_and_builds_its_curricula():
    from teacher_service.curricula import make_curriculum

    paths = sorted((ROOT / "configs").rglob("*.toml"))
    assert any(p.parent.name == "point_mass_investigation" for p in paths)
    for path in paths:
        job = load_job(path)
        assert job.runs(), path
        for spec in job.runs()[:2]:
            make_curriculum(spec.method, spec.resolved_preset(), spec.seed, **spec.curriculum)
