"""SAC on Stump Tracks: how fast the paper's SAC student trains here, alone and two side by side.

    python bench/sac_speed.py [--steps 5000]     # writes bench/results/sac_speed.json (about 10 minutes)

Each measurement is a fresh process with one torch thread, as a worker runs: the trivial preset's SAC
(batch 1000, 400/300 networks, one gradient step per 10 env steps, 10^4 random start steps) on
contexts from the uniform initial distribution. Timed apart: the 10^4 random start steps, `--steps`
learning steps after them, and `--eval-rounds` steps of the 100 test tasks played as an evaluation
plays them (one batched deterministic prediction, then 100 env steps). First one process alone, then two at once
(what a sweep runs on this 2-core machine). From the side-by-side rates follows the largest budget, in epochs of 5·10^4
steps, at which two runs finish within `--margin` of the time given by `--minutes`, counting a
worst-case evaluation (100 test tasks of 2000 steps) after every epoch: the margin (20 % by default)
is for a slower machine on the day (the same sweep ran 1.5x slower in one session than in another)
and for the rates falling as episodes grow; the result says how it was computed.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from dataclasses import replace
from typing import Any

import numpy as np
from teacher_cost import machine, write

EPOCH_STEPS = 50_000
EVAL_TASKS, MAX_EPISODE_STEPS = 100, 2000


def measure(steps: int, eval_rounds: int, seed: int) -> dict[str, Any]:
    """Rates of one SAC student in this process (run in a fresh one: imports and threads as a worker)."""
    import gymnasium as gym
    import torch

    import student_worker.envs  # noqa: F401  (registers the environments)
    from protocol.presets import STUMP_TRACKS_TRIVIAL, stump_tracks_test_set
    from student_worker.contextual import recording
    from student_worker.training import Student

    torch.set_num_threads(1)
    starts = STUMP_TRACKS_TRIVIAL.sac.learning_starts
    preset = replace(STUMP_TRACKS_TRIVIAL, epoch_steps=starts + steps)
    rng = np.random.default_rng(seed)
    lengths: list[int] = []
    student = Student(preset, seed, recording(lambda: preset.sample_initial(1, rng)[0],
                                              lambda context, episode: lengths.append(episode.length), preset.gamma),
                      total_epochs=1)
    model = student.model
    began = time.perf_counter()
    model.learn(starts, reset_num_timesteps=False)
    random_s = time.perf_counter() - began
    began = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    learning_s = time.perf_counter() - began
    # Evaluation steps as evaluate_policy_on_contexts plays them: the 100 test tasks side by side, one
    # batched deterministic prediction per step; an episode that ends starts again, so all 100 run.
    tasks = stump_tracks_test_set()
    envs = [gym.make(preset.env_id) for _ in tasks]
    observations = np.stack([env.reset(seed=i, options={"context": c})[0]
                             for i, (env, c) in enumerate(zip(envs, tasks))])
    began = time.perf_counter()
    for _ in range(eval_rounds):
        actions, _ = model.predict(observations, deterministic=True)
        for i, (env, action) in enumerate(zip(envs, actions)):
            observations[i], _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                observations[i] = env.reset(options={"context": tasks[i]})[0]
    eval_s = time.perf_counter() - began
    return {
        "random_start_steps": starts, "random_start_s": random_s, "random_steps_per_s": starts / random_s,
        "learning_steps": steps, "learning_s": learning_s, "learning_steps_per_s": steps / learning_s,
        "gradient_steps": int(model._n_updates),
        "eval_steps": eval_rounds * len(tasks), "eval_s": eval_s, "eval_steps_per_s": eval_rounds * len(tasks) / eval_s,
        "episodes": len(lengths), "mean_episode_length": float(np.mean(lengths)) if lengths else 0.0,
    }


def in_processes(count: int, steps: int, eval_rounds: int) -> list[dict[str, Any]]:
    with multiprocessing.get_context("spawn").Pool(count) as pool:
        return pool.starmap(measure, [(steps, eval_rounds, seed) for seed in range(1, count + 1)])


def budget(side_by_side: list[dict[str, Any]], minutes: float, margin: float) -> dict[str, Any]:
    """The most epochs of EPOCH_STEPS two runs side by side finish in `margin * minutes`, at the
    slower run's rates, with a worst-case evaluation after every epoch and one before the first."""
    slow = min(side_by_side, key=lambda r: r["learning_steps_per_s"])
    eval_worst_s = EVAL_TASKS * MAX_EPISODE_STEPS / slow["eval_steps_per_s"]

    def run_s(epochs: int) -> float:
        learning = epochs * EPOCH_STEPS - slow["random_start_steps"]
        return (slow["random_start_s"] + learning / slow["learning_steps_per_s"] + (epochs + 1) * eval_worst_s)

    epochs = 1
    while run_s(epochs + 1) <= margin * minutes * 60:
        epochs += 1
    return {
        "minutes": minutes, "margin": margin, "epoch_steps": EPOCH_STEPS, "epochs": epochs,
        "total_steps": epochs * EPOCH_STEPS,
        "expected_run_minutes": run_s(epochs) / 60, "worst_case_evaluation_s": eval_worst_s,
        "rule": "slowest side-by-side run: random start + learning steps at its rate + (epochs + 1) "
                "evaluations of 100 tasks x 2000 steps at its evaluation rate, within margin x minutes",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="learning steps timed after the random start")
    parser.add_argument("--eval-rounds", type=int, default=100, help="steps of the 100 evaluation tasks timed")
    parser.add_argument("--minutes", type=float, default=150.0, help="wall time allowed for two runs side by side")
    parser.add_argument("--margin", type=float, default=0.8, help="share of --minutes the expected run time may use")
    args = parser.parse_args()
    where = machine()
    alone = in_processes(1, args.steps, args.eval_rounds)
    print(f"alone: {alone[0]['learning_steps_per_s']:.0f} learning steps/s, "
          f"{alone[0]['eval_steps_per_s']:.0f} eval steps/s")
    both = in_processes(2, args.steps, args.eval_rounds)
    rates = ", ".join(f"{r['learning_steps_per_s']:.0f}" for r in both)
    print(f"two side by side: {rates} learning steps/s")
    plan = budget(both, args.minutes, args.margin)
    print(f"largest budget for two runs in {args.margin:.0%} of {args.minutes:.0f} min: {plan['epochs']} epochs "
          f"of {EPOCH_STEPS} steps ({plan['total_steps']} steps, ~{plan['expected_run_minutes']:.0f} min per run)")
    where["loadavg_after"] = list(os.getloadavg())
    path = write("sac_speed.json", {"machine": where, "alone": alone, "side_by_side": both, "budget": plan})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
