"""The Sparse Goal Reaching report on records made up to known answers: both panels' data, the table,
the Welch lines, the runs still missing."""
import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))  # scripts, not a package: they import their modules by name

import reproduce_sparse_goal_reaching as report  # noqa: E402
from report_stats import load_runs  # noqa: E402
from results_page import SPARSE_GOAL_REACHING  # noqa: E402

STEPS = [0, 50_000, 100_000]  # evaluations at epochs 0, 5, 10 of 10^4 steps


def write_record(results: Path, method: str, seed: int, success: list[float], tolerance: float) -> None:
    """A run whose episodes each last 1,000 steps, their tolerance `tolerance` before 50,000 steps and a
    tenth of it after."""
    run_dir = results / f"sparse_goal_reaching-{method}-s{seed}"
    run_dir.mkdir(parents=True)
    config = {"epochs": 10, "method": method, "preset": "sparse_goal_reaching", "seed": seed, "window": 2,
              "run_id": run_dir.name}
    (run_dir / "config.json").write_text(json.dumps({"config": config}))
    with open(run_dir / "evaluations.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["epoch", "env_steps", "return", "success_rate", "episodes"])
        for epoch, steps, rate in zip((0, 5, 10), STEPS, success):
            writer.writerow([epoch, steps, -100.0, rate, 200])
    with open(run_dir / "trace.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["episode", "context_id", "distribution_version", "x_goal", "y_goal", "tolerance", "return",
                         "length", "success"])
        for episode in range(100):
            start = episode * 1000
            writer.writerow([episode, episode, 0, 0.0, 0.0, tolerance if start < 50_000 else tolerance / 10, -1.0,
                             1000, False])
    if method != "random":  # a teacher update every 10,000 steps, the particles' tolerance a tenth of the dealt one
        with open(run_dir / "metrics.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["env_steps", "curriculum/particle_mean_tolerance", "curriculum/delta",
                             *(["cp_drl/causal_misalignment"] if method == "cp_drl" else [])])
            for update in range(10):
                cm = [1.0 if update < 4 else 0.1] if method == "cp_drl" else []
                writer.writerow([update * 10_000, 20.0 / (update + 1) ** 2, 0.6, *cm])
    (run_dir / "record.json").write_text(json.dumps({"run_id": run_dir.name, "wall_time_s": 600.0}))


@pytest.fixture()
def results(tmp_path: Path) -> Path:
    results = tmp_path / "results"
    for seed, (high, low) in enumerate([(0.6, 0.4), (0.5, 0.3)], start=1):
        write_record(results, "currot", seed, [0.0, 0.2, high], 8.0)
        write_record(results, "cp_drl", seed, [0.0, 0.1, low], 4.0)
    return results


def test_the_median_tolerance_is_per_interval_between_evaluations(results: Path) -> None:
    run = next(r for r in load_runs(results) if r.method == "currot")
    steps, medians = report.median_tolerance(run)
    assert steps.tolist() == STEPS[1:]
    assert medians.tolist() == pytest.approx([8.0, 0.8])


def test_the_section_has_both_methods_the_welch_lines_and_the_missing_runs(results: Path, tmp_path: Path) -> None:
    lines = report.section(results, tmp_path, "abc1234")
    text = "\n".join(lines)
    assert lines[0] == SPARSE_GOAL_REACHING
    assert "| cp_drl | 2 | 35.0 ± " in text and "| currot | 2 | 55.0 ± " in text  # final rates in %
    assert "| 0.80 ± 0.00 |" in text and "| 0.40 ± 0.00 |" in text  # the last interval's median tolerance
    assert "success rate at the last evaluation (percentage points), cp_drl − currot = -20.0, Welch t = " in text
    assert "cp_drl − random" not in text  # no records of random
    assert "`sparse_goal_reaching-random-s1`, `sparse_goal_reaching-random-s2`" in text  # the unfinished runs
    assert "10 epochs of 10,000 env steps against the paper's 400 × 10,000 = 4,000,000 (2.5% of it)" in text
    assert "not after the last epoch, so the last is after 10 epochs (100,000 env steps)" in text
    assert (tmp_path / "sgr_success_tolerance.png").stat().st_size > 10_000
    assert np.isfinite(float(text.split("Welch t = ")[1].split(",")[0]))
    # tolerance 20 / (u + 1)^2: below 1 at update 4 (40k steps), never below 0.1 in 10; CM > 0.6 at 4 of 10
    assert "| cp_drl | 40k, 40k | never, never | 40%, 40% |" in text
    assert "| currot | 40k, 40k | never, never | – |" in text


def test_without_records_the_section_says_how_to_make_them(tmp_path: Path) -> None:
    lines = report.section(tmp_path / "none", tmp_path, "abc1234")
    assert lines[0] == SPARSE_GOAL_REACHING and "No records yet" in "\n".join(lines)
