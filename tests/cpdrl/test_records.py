"""Run records: the small files a sweep keeps, and the skipping of runs already recorded."""
import gzip
import json

import torch

from cpdrl.config import JobConfig
from cpdrl.launcher import Launcher
from cpdrl.records import cpu_model, export_record, has_record


def fake_run_dir(root, run_id):
    d = root / run_id
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"config": {"run_id": run_id}, "config_hash": "abc"}))
    (d / "metrics.csv").write_text("episodes,x\n40,1.0\n")
    (d / "evaluations.csv").write_text("epoch,return\n0,0.5\n")
    (d / "trace.csv").write_text("episode,gate_pos\n0,1.0\n")
    (d / "episodes.log").write_bytes(b"\x00" * 1000)  # stays local
    return d


def test_export_keeps_the_small_files_and_marks_completion_last(tmp_path):
    run_dir = fake_run_dir(tmp_path / "runs", "point_mass-cp_drl-s1")
    results = tmp_path / "results"
    assert not has_record(results, run_dir.name)
    target = export_record(run_dir, results, wall_time_s=600.04)
    assert has_record(results, run_dir.name)
    assert sorted(p.name for p in target.iterdir()) == [
        "config.json", "evaluations.csv", "metrics.csv", "record.json", "trace.csv.gz"
    ]
    assert gzip.open(target / "trace.csv.gz", "rt").read() == "episode,gate_pos\n0,1.0\n"
    record = json.loads((target / "record.json").read_text())
    assert record["wall_time_s"] == 600.0 and record["run_id"] == run_dir.name
    assert "launches" not in record  # not known (a leased run's finished.json from an older teacher)
    resumed = json.loads((export_record(run_dir, results, 900.0, launches=2) / "record.json").read_text())
    assert resumed["wall_time_s"] == 900.0 and resumed["launches"] == 2


def test_a_record_names_the_cpu_model_and_torchs_cpu_capability(tmp_path):
    record = json.loads((export_record(fake_run_dir(tmp_path / "runs", "r"), tmp_path / "results", 1.0)
                         / "record.json").read_text())
    assert record["machine"]["cpu"] == cpu_model() != ""
    assert record["machine"]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert record["machine"]["torch"] == torch.__version__
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) CPU @ 2.20GHz\n")
    assert cpu_model(cpuinfo) == "Intel(R) Xeon(R) CPU @ 2.20GHz"
    assert cpu_model(tmp_path / "absent") != ""  # platform's word for it


def test_a_sweep_skips_recorded_runs(tmp_path):
    job = JobConfig.from_dict({"methods": ["cp_drl", "currot"], "seeds": [1, 2], "out": str(tmp_path / "runs")})
    export_record(fake_run_dir(tmp_path / "runs", "point_mass-currot-s1"), tmp_path / "results", 1.0)
    launcher = Launcher(job, results=tmp_path / "results")
    assert list(launcher.specs) == ["point_mass-cp_drl-s1", "point_mass-cp_drl-s2", "point_mass-currot-s2"]
    assert launcher.skipped == ["point_mass-currot-s1"]
    assert "--only" in launcher.teacher_command() and "point_mass-currot-s1" not in launcher.teacher_command()
