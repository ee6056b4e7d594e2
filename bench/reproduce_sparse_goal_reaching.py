"""Sparse Goal Reaching report: the reduced-budget comparison's section of docs/RESULTS.md and its figure.

    python bench/reproduce_sparse_goal_reaching.py [--out docs] [--results DIR]

Reads the run records in results/sparse_goal_reaching_reduced/, made by `cpdrl sweep
configs/sparse_goal_reaching_reduced.toml --results results/sparse_goal_reaching_reduced`, and draws the
paper's two panels (its appendix figure "Performance comparison of curriculum methods in Sparse Goal
Reaching"): (a) the success rate on feasible target goals, each evaluation 200 episodes of the
stochastic policy on goals at tolerance 0.05 between the walls; (b) the median tolerance of the contexts
dealt since the previous evaluation, as the CP-DRL repository's misc/visualize_maze_results.py takes it.
Only this section is rewritten (bench/results_page.py).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import EngFormatter  # noqa: E402
from report_stats import Run, by_method, fmt, load_runs, t_interval, welch_lines  # noqa: E402
from results_page import SPARSE_GOAL_REACHING as TITLE  # noqa: E402
from results_page import hand_notes, write_section  # noqa: E402

from cpdrl.config import load_job  # noqa: E402
from cpdrl.records import current_commit  # noqa: E402
from protocol.presets import get_preset  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = "configs/sparse_goal_reaching_reduced.toml"  # as the page names it; read from ROOT
RESULTS = Path("results/sparse_goal_reaching_reduced")
PRESET = get_preset("sparse_goal_reaching")
PAIRS = (("cp_drl", "currot"), ("cp_drl", "random"), ("currot", "random"))
LAST_EVALUATIONS = 3  # the late window of the comparisons
PAPER = ("\"CP-DRL underperforms compared to CURROT\" (its appendix \"When Causal Signals Fail\", 10 seeds, 400 "
         "epochs of 10⁴ steps; its text gives no numbers): the tasks differ in goal only, so the disagreements "
         "are noise and \"CP-DRL degenerates into a noisier variant of CURROT\"")


def success_curve(runs: list[Run]) -> tuple[np.ndarray, np.ndarray]:
    """Env steps and per-run success rates in % (runs × evaluations), runs cut to the shortest."""
    length = min(len(r.evaluations["epoch"]) for r in runs)
    return (runs[0].evaluations["env_steps"][:length],
            100 * np.stack([r.evaluations["success_rate"][:length] for r in runs]))


def median_tolerance(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """Per evaluation after the first: its env steps and the median tolerance of the contexts of the
    episodes that started since the evaluation before it."""
    starts = np.cumsum(run.trace["length"]) - run.trace["length"]
    steps = run.evaluations["env_steps"]
    medians = [np.median(run.trace["tolerance"][(starts >= lo) & (starts < hi)])
               if np.any((starts >= lo) & (starts < hi)) else np.nan for lo, hi in zip(steps[:-1], steps[1:])]
    return steps[1:], np.array(medians)


def plot(groups: dict[str, list[Run]], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for method, runs in groups.items():
        steps, success = success_curve(runs)
        line, = axes[0].plot(steps, success.mean(axis=0), marker="o", ms=3,
                             label=f"{method} ({len(runs)} seed{'s' if len(runs) > 1 else ''})")
        axes[0].fill_between(steps, success.min(axis=0), success.max(axis=0), color=line.get_color(), alpha=0.15)
        curves = [median_tolerance(r) for r in runs]
        length = min(len(c[0]) for c in curves)
        tolerance = np.stack([c[1][:length] for c in curves])
        axes[1].plot(curves[0][0][:length], np.nanmean(tolerance, axis=0), marker="o", ms=3, color=line.get_color())
        axes[1].fill_between(curves[0][0][:length], np.nanmin(tolerance, axis=0), np.nanmax(tolerance, axis=0),
                             color=line.get_color(), alpha=0.15)
    axes[0].set(xlabel="env steps", ylabel="success rate on feasible target goals (%)", ylim=(0, 100))
    axes[1].set(xlabel="env steps", ylabel="median tolerance of the dealt contexts", yscale="log")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_formatter(EngFormatter())
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def table(groups: dict[str, list[Run]]) -> list[str]:
    lines = ["| method | seeds | success rate at the last evaluation (%) | best mean success rate (%, at env steps) "
             "| median tolerance dealt, last interval | wall time per run |", "|---|---|---|---|---|---|"]
    for method, runs in groups.items():
        steps, success = success_curve(runs)
        mean = success.mean(axis=0)
        best = int(np.argmax(mean))
        last_tolerance = np.array([median_tolerance(r)[1][-1] for r in runs])
        wall = np.mean([r.record["wall_time_s"] for r in runs]) / 60
        lines.append(f"| {method} | {len(runs)} | {fmt(*t_interval(success[:, -1]), digits=1)} "
                     f"| {mean[best]:.1f} ({int(steps[best]):,}) | {fmt(*t_interval(last_tolerance), digits=2)} "
                     f"| {wall:.0f} min |")
    return lines


def steps_until_tolerance_below(run: Run, threshold: float) -> float:
    """Env steps at the first teacher update whose particles' mean tolerance is below `threshold` (nan if
    none was, or the method has no particles)."""
    tolerance = run.metrics.get("curriculum/particle_mean_tolerance")
    below = np.flatnonzero(tolerance < threshold) if tolerance is not None else np.array([])
    return float(run.metrics["env_steps"][below[0]]) if below.size else np.nan


def share_of_updates_cm_above_delta(run: Run) -> float:
    """Of the teacher's updates, the share whose batch's mean causal misalignment alone exceeded delta:
    there every context of the batch passed CURROT's performance constraint, whatever its success."""
    cm, delta = run.metrics.get("cp_drl/causal_misalignment"), run.metrics.get("curriculum/delta")
    return float(np.mean(cm > delta)) if cm is not None and delta is not None else np.nan


def pace(groups: dict[str, list[Run]]) -> list[str]:
    """How fast each curriculum went to the target's tolerance, per seed, and how often CM alone passed delta."""
    def steps(value: float) -> str:
        return "never" if np.isnan(value) else f"{value / 1e3:.0f}k"

    lines = ["**The curricula's pace** (each run's metrics.csv, a row per teacher update): when the particles' "
             "mean tolerance first fell below 1 and 0.1 (the target's is 0.05), and how many updates had a batch "
             "whose mean CM alone exceeded δ.", "",
             "| method | env steps until the particles' mean tolerance < 1 (per seed) | … < 0.1 "
             "| updates with the batch's mean CM > δ |", "|---|---|---|---|"]
    for method, runs in groups.items():
        if "curriculum/particle_mean_tolerance" not in runs[0].metrics:
            continue  # no particles (random)
        shares = [share_of_updates_cm_above_delta(r) for r in runs]
        share = "–" if np.isnan(shares).all() else ", ".join(f"{s:.0%}" for s in shares)
        lines.append(f"| {method} | {', '.join(steps(steps_until_tolerance_below(r, 1.0)) for r in runs)} "
                     f"| {', '.join(steps(steps_until_tolerance_below(r, 0.1)) for r in runs)} | {share} |")
    return lines + [""] if len(lines) > 4 else []


def comparisons(groups: dict[str, list[Run]]) -> list[str]:
    """Welch tests of the success rate (final, and over the last evaluations) for each pair of methods."""
    metrics = (("success rate at the last evaluation (percentage points)",
                lambda r: 100 * r.evaluations["success_rate"][-1]),
               (f"mean success rate over the last {LAST_EVALUATIONS} evaluations (percentage points)",
                lambda r: 100 * float(np.mean(r.evaluations["success_rate"][-LAST_EVALUATIONS:]))))
    return welch_lines(groups, metrics, PAIRS)


def unfinished(runs: list[Run]) -> list[str]:
    recorded = {r.run_id for r in runs}
    missing = [spec.run_id for spec in load_job(ROOT / CONFIG).runs() if spec.run_id not in recorded]
    if not missing:
        return []
    return [f"**Unfinished:** {len(runs)} of {len(runs) + len(missing)} runs recorded; not yet run: "
            f"{', '.join(f'`{m}`' for m in missing)} (the same sweep command runs them, one pair at a time with "
            "`--methods` and `--seeds`).", ""]


def section(results: Path, figures: Path, commit: str) -> list[str]:
    runs = load_runs(results)
    lines = [TITLE, ""]
    if not runs:
        return lines + [f"(No records yet: the comparison is run with `cpdrl sweep {CONFIG} --results {results}`, "
                        "one pair at a time.)", ""]
    groups = by_method(runs)
    epochs = sorted({int(r.config["epochs"]) for r in runs})
    paper_steps = PRESET.epochs * PRESET.epoch_steps
    last_epoch = min(r.evaluations["epoch"][-1] for r in runs)
    last_steps = min(r.evaluations["env_steps"][-1] for r in runs)
    eval_every = load_job(ROOT / CONFIG).evaluation.get("eval_every", PRESET.eval_every)
    figure = "sgr_success_tolerance.png"
    plot(groups, figures / figure)
    caption = f"`python bench/reproduce_sparse_goal_reaching.py` at commit {commit}, from the records in {results}/"
    return lines + [
        f"**A reduced budget, not the paper's:** {', '.join(str(e) for e in epochs)} epochs of "
        f"{PRESET.epoch_steps:,} env steps against the paper's {PRESET.epochs} × {PRESET.epoch_steps:,} = "
        f"{paper_steps:,} ({max(epochs) * PRESET.epoch_steps / paper_steps:.1%} of it), sized in the header of "
        f"{CONFIG}. Evaluations as the maze experiment's: 200 episodes of the stochastic policy on feasible "
        f"target goals (tolerance 0.05), after every {eval_every}th epoch of training from none on, and not after "
        f"the last epoch, so the last is after {last_epoch:.0f} epochs ({last_steps:,.0f} env steps); intervals "
        f"are 95 % t-intervals over seeds. Records made by `cpdrl sweep {CONFIG} --results {results}`.",
        "",
        *table(groups),
        "",
        *comparisons(groups),
        *pace(groups),
        *unfinished(runs),
        f"The paper: {PAPER}.",
        "",
        *hand_notes("sparse_goal_reaching_notes.md"),
        f"![sparse goal reaching](figures/{figure})\n\n*(a) Success rate on feasible target goals and (b) the "
        "median tolerance of the contexts dealt since the evaluation before, over env steps: the mean over "
        f"seeds, their range shaded. {caption}.*",
        "",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs")
    parser.add_argument("--results", type=Path, default=RESULTS)
    args = parser.parse_args()
    figures = Path(args.out) / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    lines = section(args.results, figures, current_commit())
    print(f"wrote {write_section(Path(args.out) / 'RESULTS.md', lines)}")


if __name__ == "__main__":
    main()
