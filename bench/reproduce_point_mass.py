"""Point Mass reproduction report: reads the run records in results/point_mass/ (and the
investigation's in results/point_mass_investigation/<variant>/) and writes the Point Mass section of
docs/RESULTS.md, the page's other sections kept (bench/results_page.py), and its figures in docs/figures/.

    python bench/reproduce_point_mass.py [--results results/point_mass] [--out docs]

The records come from `cpdrl sweep configs/point_mass_paper.toml ...` and `cpdrl sweep
configs/point_mass_investigation/<variant>.toml ...` (see the README); this script only reads them, so
the figures and the tables can be redone from a fresh clone.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from report_stats import METHOD_ORDER, Run, by_method, fmt, load_runs, t_interval, welch_test  # noqa: E402
from results_page import POINT_MASS as TITLE  # noqa: E402
from results_page import write_section

from cpdrl.records import current_commit  # noqa: E402
from protocol.presets import POINT_MASS  # noqa: E402

EPOCH_STEPS = 4096
FINAL_EPOCH = 195
LATE_EPOCHS = (150, 195)
EARLY_EPOCHS = (20, 100)  # where the curves of figure (a) part: the speed of convergence
RETURN_MARK = 5.0
TARGET_POS, TARGET_WIDTH = 3.0, 0.5
PAPER = {  # ALGORITHM.md section 5 / the paper's Experiments section: mean ± 95 % CI at epoch 195, 10 seeds
    "cp_drl": "6.17 ± 0.08",
    "currot": "5.6 ± 0.34",
    "random": "(plot only)",
    "default": "(plot only)",
}
NOTES = Path(__file__).with_name("point_mass_notes.md")
INVESTIGATION = Path("results/point_mass_investigation")
PLATEAU_EPOCHS = (75, 95)  # the investigation's 100-epoch runs: past the plateau of the 200-epoch curves
VARIANTS = {  # what each configs/point_mass_investigation/<variant>.toml changes, and from which baseline
    "bootstrap_off": ("PPO does not bootstrap at the time limit (`[ppo] bootstrap_timeouts = false`), as the "
                      "reference's SB3 1.3.0", "bootstrap"),
    "cm_shuffled": ("CP-DRL ranks each context with another episode's bonus of its batch "
                    "(`bonus_pairing = \"shuffled\"`)", "bootstrap"),
    "cm_batch_mean": ("CP-DRL ranks every context with the batch's mean bonus, i.e. CURROT with δ lowered by the "
                      "running mean bonus (`bonus_pairing = \"batch_mean\"`)", "default"),
    "n_update_20": ("a teacher update every 20 episodes instead of 40 (`n_update = 20`)", "default"),
    "alignment_reference": ("the reference code's off-by-one alignment of the causal models "
                            "(`alignment = \"reference\"`)", "default"),
    "separate_networks": ("SB3 2.x's separate actor and critic instead of the shared trunk "
                          "(`[ppo] shared_trunk = false`)", "default"),
}
BASELINE_NAMES = {"bootstrap": "bootstrap on", "default": "project default"}


def trace_epochs(run: Run) -> np.ndarray:
    """The epoch each episode of the run's trace started in."""
    return (np.cumsum(run.trace["length"]) - run.trace["length"]) // EPOCH_STEPS


def threshold_epoch(run: Run) -> float:
    """The epoch of the first update whose batch passed CURROT's threshold (nan: never, or no gate)."""
    m = run.metrics
    if "curriculum/threshold_reached" not in m:
        return float("nan")
    opened = np.flatnonzero(m["curriculum/threshold_reached"] > 0)
    return float(m["env_steps"][opened[0]] // EPOCH_STEPS) if opened.size else float("nan")


def caption(figure: str) -> str:
    return (f"`python bench/reproduce_point_mass.py` at commit {current_commit()}, from the records in "
            "results/point_mass/")


# --- figures -------------------------------------------------------------------------------------


def plot_returns(groups: dict[str, list[Run]], path: Path, dashed: dict[str, list[Run]] | None = None) -> None:
    """Mean and 95 % band per method; `dashed` groups (same colours, no band) for comparison."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    epochs = np.arange(0, FINAL_EPOCH + 1, 5)
    colours = {}
    for method, runs in groups.items():
        curves = np.stack([r.returns_at(epochs) for r in runs])
        stats_ = [t_interval(curves[:, i]) for i in range(len(epochs))]
        mean = np.array([s[0] for s in stats_])
        half = np.nan_to_num(np.array([s[1] for s in stats_]))
        (line,) = ax.plot(epochs, mean, label=f"{method} ({len(runs)} seeds)")
        colours[method] = line.get_color()
        ax.fill_between(epochs, mean - half, mean + half, alpha=0.2)
    for method, runs in (dashed or {}).items():
        if method in colours:
            mean = np.nanmean(np.stack([r.returns_at(epochs) for r in runs]), axis=0)
            ax.plot(epochs, mean, ls="--", lw=1, color=colours[method], label=f"{method}, bootstrap at time limit")
    ax.set(xlabel="epoch (4096 env steps)", ylabel="cum. disc. return (γ = 0.95), 100 target contexts")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def distances_by_epoch(run: Run) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per epoch: median | |gate_pos| - 3 | and median |gate_width - 0.5| of the contexts dealt."""
    epochs = trace_epochs(run)
    pos = np.abs(np.abs(run.trace["gate_pos"]) - TARGET_POS)
    width = np.abs(run.trace["gate_width"] - TARGET_WIDTH)
    grid = np.arange(int(epochs.max()) + 1) if epochs.size else np.zeros(0, int)
    med = lambda v: np.array([np.median(v[epochs == e]) if np.any(epochs == e) else np.nan for e in grid])  # noqa: E731
    return grid, med(pos), med(width)


def plot_distances(groups: dict[str, list[Run]], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for method, runs in groups.items():
        per_run = [distances_by_epoch(r) for r in runs]
        length = min(len(g) for g, _, _ in per_run)
        for ax, index, label in ((axes[0], 1, "gate position"), (axes[1], 2, "gate width")):
            values = np.stack([p[index][:length] for p in per_run])
            mean = np.nanmean(values, axis=0)
            ax.plot(np.arange(length), mean, label=method)
            ax.set(xlabel="epoch", ylabel=f"median distance to target {label}")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_yscale("symlog", linthresh=1e-3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_particles(groups: dict[str, list[Run]], path: Path) -> None:
    shown = [(m, runs[0]) for m, runs in groups.items() if runs[0].particles]
    if not shown:
        return
    updates = np.unique(shown[0][1].particles["update"])
    picks = updates[np.linspace(0, len(updates) - 1, min(4, len(updates))).astype(int)]
    fig, axes = plt.subplots(len(shown), len(picks), figsize=(3.2 * len(picks), 3 * len(shown)), squeeze=False)
    for row, (method, run) in enumerate(shown):
        p = run.particles
        for col, update in enumerate(picks):
            ax = axes[row][col]
            at = p["update"] == update
            epoch = int(p["episodes"][at][0]) if at.any() else 0
            ax.scatter(p["gate_pos"][at], p["gate_width"][at], s=6, alpha=0.6)
            ax.scatter([-TARGET_POS, TARGET_POS], [TARGET_WIDTH] * 2, marker="*", s=120, c="red", label="target")
            ax.set(xlim=(-4.2, 4.2), ylim=(0.3, 8.2),
                   title=f"{method} s{run.seed}, update {int(update)} ({epoch} episodes)")
            ax.title.set_fontsize(8)
    for ax in axes[-1]:
        ax.set_xlabel("gate position")
    for row in axes:
        row[0].set_ylabel("gate width")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def per_epoch(run: Run, column: str, epochs: np.ndarray) -> np.ndarray:
    """A per-update metric averaged over the updates that fall in each epoch (nan where none)."""
    m = run.metrics
    if column not in m:
        return np.full(len(epochs), np.nan)
    at = m["env_steps"] // EPOCH_STEPS
    return np.array([np.mean(m[column][at == e]) if np.any(at == e) else np.nan for e in epochs])


def plot_bonus(groups: dict[str, list[Run]], path: Path, delta: float) -> None:
    """(e) CP-DRL's bonus over time, and the mean of what each update ranks against the threshold δ."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    epochs = np.arange(FINAL_EPOCH + 5)
    panels = ((axes[0], "cp_drl/causal_misalignment", "mean causal-misalignment bonus per update"),
              (axes[1], "curriculum/batch_mean_return", "what CURROT ranks: R (CURROT), R + CM (CP-DRL)"))
    for ax, column, label in panels:
        for method, runs in groups.items():
            values = np.stack([per_epoch(r, column, epochs) for r in runs])
            if np.all(np.isnan(values)):
                continue
            with np.errstate(all="ignore"):
                ax.plot(epochs, np.nanmean(values, axis=0), lw=1, label=f"{method} ({len(runs)} seeds)")
        ax.set(xlabel="epoch", ylabel=label)
        ax.grid(alpha=0.3)
    axes[1].axhline(delta, color="k", ls=":", lw=1, label=f"δ = {delta:g}")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- the page ------------------------------------------------------------------------------------


def summary_table(groups: dict[str, list[Run]]) -> list[str]:
    lines = [
        "| method | seeds | return at epoch 195 | mean over epochs 150–195 | paper, epoch 195 "
        "| first epoch ≥ 5 (median; never) | wall time per run |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, runs in groups.items():
        final = np.array([r.returns_at(np.array([FINAL_EPOCH]))[0] for r in runs])
        late_means = np.array([window_mean(r, LATE_EPOCHS) for r in runs])
        firsts = np.array([r.first_epoch_reaching(RETURN_MARK) for r in runs])
        reached = firsts[np.isfinite(firsts)]
        first = f"{np.median(reached):.0f}; {int(np.sum(~np.isfinite(firsts)))}" if reached.size else f"–; {len(runs)}"
        wall = np.mean([r.record["wall_time_s"] for r in runs]) / 60
        lines.append(
            f"| {method} | {len(runs)} | {fmt(*t_interval(final))} | {fmt(*t_interval(late_means))} | {PAPER[method]} "
            f"| {first} | {wall:.1f} min |"
        )
    return lines


def welch(groups: dict[str, list[Run]]) -> list[str]:
    if "cp_drl" not in groups or "currot" not in groups:
        return ["(Welch test: needs both cp_drl and currot records.)"]
    lines = []
    for label, metric in (
        ("return at epoch 195", lambda r: r.returns_at(np.array([FINAL_EPOCH]))[0]),
        ("mean over epochs 150–195", lambda r: window_mean(r, LATE_EPOCHS)),
        (f"mean over epochs {EARLY_EPOCHS[0]}–{EARLY_EPOCHS[1]} (speed)", lambda r: window_mean(r, EARLY_EPOCHS)),
    ):
        test = welch_test(np.array([metric(r) for r in groups["cp_drl"]]),
                          np.array([metric(r) for r in groups["currot"]]))
        if test is None:
            lines.append(f"- {label}: too few seeds for a Welch test.")
            continue
        difference, t, p, n_a, n_b = test
        lines.append(f"- {label}: CP-DRL − CURROT = {difference:+.2f}, Welch t = {t:.2f}, p = {p:.3f} "
                     f"({n_a} vs {n_b} seeds)")
    return lines


def per_run_table(runs: list[Run]) -> list[str]:
    lines = [
        "| run | min_ret | threshold gate opened (epoch) | mean CM bonus: first 10 / last 10 updates / all "
        "| return at 195 |",
        "|---|---|---|---|---|",
    ]
    for run in sorted(runs, key=lambda r: (METHOD_ORDER.index(r.method), r.seed)):
        m = run.metrics
        min_ret = f"{m['curriculum/min_ret'][0]:.2f}" if "curriculum/min_ret" in m else "–"
        cm = m.get("cp_drl/causal_misalignment")
        bonus = f"{np.mean(cm[:10]):.2f} / {np.mean(cm[-10:]):.2f} / {np.mean(cm):.2f}" if cm is not None else "–"
        gate = threshold_epoch(run)
        final = run.returns_at(np.array([FINAL_EPOCH]))[0]
        lines.append(f"| {run.run_id} | {min_ret} | {'–' if not np.isfinite(gate) else int(gate)} | {bonus} "
                     f"| {fmt(final, np.nan)} |")
    return lines


def window_mean(run: Run, window: tuple[int, int]) -> float:
    """Per run, the mean of its evaluations over an epoch window (one evaluation can swing by points)."""
    return float(np.nanmean(run.returns_at(np.arange(window[0], window[1] + 1, 5))))


def plateau_mean(run: Run) -> float:
    return window_mean(run, PLATEAU_EPOCHS)


def investigation_table(baselines: dict[str, list[Run]], root: Path) -> list[str]:
    """Each variant against its baseline's records over the same epochs: the same seeds, and all seeds."""
    variants = [(name, load_runs(root / name)) for name in VARIANTS if (root / name).is_dir()]
    variants = [(name, runs) for name, runs in variants if runs]
    if not variants:
        return ["(No investigation records yet: `results/point_mass_investigation/` is empty.)"]
    lo, hi = PLATEAU_EPOCHS
    lines = [
        f"| variant | from | method | seeds | mean return, epochs {lo}–{hi} | baseline, same seeds "
        "| baseline, all seeds | first epoch ≥ 5 (median; never) | gate opened (median epoch) | mean CM bonus |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, runs in variants:
        baseline = VARIANTS[name][1]
        reference_groups = by_method(baselines[baseline])
        for method, group in by_method(runs).items():
            seeds = {r.seed for r in group}
            reference = reference_groups.get(method, [])
            same = np.array([plateau_mean(r) for r in reference if r.seed in seeds])
            everyone = np.array([plateau_mean(r) for r in reference])
            firsts = np.array([r.first_epoch_reaching(RETURN_MARK) for r in group])
            reached = firsts[np.isfinite(firsts)]
            first = (f"{np.median(reached):.0f}; {int(np.sum(~np.isfinite(firsts)))}" if reached.size
                     else f"–; {len(group)}")
            gates = np.array([threshold_epoch(r) for r in group])
            gate = f"{np.nanmedian(gates):.0f}" if np.isfinite(gates).any() else "–"
            bonus = [np.mean(r.metrics["cp_drl/causal_misalignment"]) for r in group
                     if "cp_drl/causal_misalignment" in r.metrics]
            lines.append(
                f"| {name} | {BASELINE_NAMES[baseline]} | {method} | {','.join(str(s) for s in sorted(seeds))} "
                f"| {fmt(*t_interval(np.array([plateau_mean(r) for r in group])))} "
                f"| {fmt(*t_interval(same))} | {fmt(*t_interval(everyone))} | {first} | {gate} "
                f"| {f'{np.mean(bonus):.2f}' if bonus else '–'} |"
            )
    lines += ["", *[f"- `{name}`: {VARIANTS[name][0]}." for name, _ in variants]]
    lines += ["", *prefix_check(baselines["default"], dict(variants).get("bootstrap_off", []))]
    return lines


def prefix_check(default: list[Run], bootstrap_off: list[Run]) -> list[str]:
    """The bootstrap_off runs have the project default's config with 100 epochs: are they the first 100
    epochs of the default's 200-epoch runs of the same seeds (a check that runs replay exactly)?"""
    full = {(r.method, r.seed): r for r in default}
    pairs = [(r, full[(r.method, r.seed)]) for r in bootstrap_off if (r.method, r.seed) in full]
    if not pairs:
        return []
    gaps = [np.max(np.abs(short.evaluations["return"] - long.returns_at(short.evaluations["epoch"])))
            for short, long in pairs]
    return [
        f"Replay check: the {len(pairs)} `bootstrap_off` runs (100 epochs) against the first 100 epochs of the",
        "project-default runs of the same method and seed (200 epochs, other processes): largest",
        f"difference of an evaluation return {max(gaps):.3g}.",
    ]


def write_page(runs: list[Run], out: Path, bootstrap: list[Run], investigation: Path = INVESTIGATION) -> Path:
    """The page's Point Mass section from the project-default records (`runs`), the bootstrap-on records
    and the variants'; the page's other sections stay as they are."""
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    groups = by_method(runs)
    plot_returns(groups, figures / "pm_returns.png", dashed=by_method(bootstrap))
    plot_distances(groups, figures / "pm_context_distance.png")
    plot_particles(groups, figures / "pm_particles.png")
    plot_bonus(groups, figures / "pm_bonus.png", delta=POINT_MASS.currot.delta)
    machine = runs[0].record.get("machine", {}) if runs else {}
    section = [
        TITLE,
        "",
        f"Generated by `python bench/reproduce_point_mass.py` at commit {current_commit()} from the {len(runs)} "
        "run records in",
        "`results/point_mass/` (made by `cpdrl sweep configs/point_mass_paper.toml --methods cp_drl,currot "
        "--seeds 1-10`",
        "and `... --methods random,default --seeds 1-3`; each record names the commit that trained it), at the project",
        "defaults: PPO as the reference's SB3 1.3.0 ran it, with no bootstrap at the time limit (see the investigation",
        "below; the earlier default, SB3 2.x's bootstrap, is the second table and the dashed curves). The paper's",
        "protocol: 200 epochs of 4096 steps, evaluation every 5 epochs on 100 fresh target contexts with the "
        "stochastic",
        "policy, mean discounted return (γ = 0.95); intervals are 95 % t-intervals over seeds.",
        f"Machine: {machine.get('processor') or 'x86_64'}, 2 cores, Python {machine.get('python', '?')}; "
        "two runs side by side.",
        "",
        "## Summary",
        "",
        *summary_table(groups),
        "",
        *welch(groups),
        "",
        "### With SB3 2.x's bootstrap of the value at the time limit (`bootstrap_timeouts = true`)",
        "",
        "Records in `results/point_mass_bootstrap/`, made by `cpdrl sweep configs/point_mass_bootstrap.toml",
        "--results results/point_mass_bootstrap` (then the default; same protocol):",
        "",
        *(summary_table(by_method(bootstrap)) if bootstrap else ["(no records)"]),
        "",
        *(welch(by_method(bootstrap)) if bootstrap else []),
        "",
        "## Figures",
        "",
        "![evaluation return](figures/pm_returns.png)\n\n"
        f"*(a) Evaluation return over epochs, mean and 95 % band over seeds. {caption('a')}.*",
        "",
        "![context distance](figures/pm_context_distance.png)\n\n"
        "*(b, c) Median distance of the dealt contexts to the target gate position (| |pos| − 3 |) and width "
        f"(|w − 0.5|), per epoch, mean over seeds. {caption('b')}.*",
        "",
        "![bonus](figures/pm_bonus.png)\n\n"
        "*(e) Left: CP-DRL's causal-misalignment bonus, the mean over each update's episodes; right: the mean over "
        "each update's episodes of what CURROT ranks and compares with its threshold δ, the return R (CURROT) or "
        f"R + CM (CP-DRL). Per epoch, mean over seeds. {caption('e')}.*",
        "",
        "![particles](figures/pm_particles.png)\n\n"
        f"*(d) The particle set of seed 1 at four updates, target gates marked. {caption('d')}.*",
        "",
        "## Per run",
        "",
        *per_run_table(runs),
        "",
        "## Investigation: what changes the scores",
        "",
        f"Generated from the records in `{investigation}/<variant>/`, made by `cpdrl sweep",
        "configs/point_mass_investigation/<variant>.toml --results results/point_mass_investigation/<variant>`:",
        "one switch at a time, 100 epochs each (the 200-epoch curves plateau by epoch 75), seeds 1–3, compared with",
        "the 200-epoch records of their baseline over the same epochs "
        f"{PLATEAU_EPOCHS[0]}–{PLATEAU_EPOCHS[1]} (per seed, the mean of the five",
        "evaluations; then mean and 95 % t-interval over seeds). The first two variants start from the earlier",
        "default, SB3 2.x's bootstrap at the time limit (`results/point_mass_bootstrap/`); the first of them, no",
        "bootstrap, became the project default, and the later variants start from it (`results/point_mass/`).",
        "",
        *investigation_table({"bootstrap": bootstrap, "default": runs}, investigation),
        "",
    ]
    if NOTES.exists():  # the hand-written analysis, kept beside the script so a rerun keeps it
        section += [NOTES.read_text()]
    return write_section(out / "RESULTS.md", [*section, ""])  # a blank line between the notes and the next section


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", default="results/point_mass")
    parser.add_argument("--bootstrap", default="results/point_mass_bootstrap", help="the bootstrap-on records")
    parser.add_argument("--out", default="docs")
    args = parser.parse_args()
    runs = load_runs(Path(args.results))
    if not runs:
        raise SystemExit(f"no run records in {args.results}: run the sweep first (see the README)")
    bootstrap = load_runs(Path(args.bootstrap))
    print(f"wrote {write_page(runs, Path(args.out), bootstrap)} from {len(runs)} + {len(bootstrap)} runs")


if __name__ == "__main__":
    main()
