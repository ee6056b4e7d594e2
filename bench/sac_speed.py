"""SAC on Stump Tracks or Sparse Goal Reaching: how fast the SAC student trains here, alone and two side by side.

    python bench/sac_speed.py [--steps 5000]     # writes bench/results/sac_speed.json (about 10 minutes)
    python bench/sac_speed.py --preset sparse_goal_reaching    # bench/results/sac_speed_sparse_goal_reaching.json

Each measurement is a fresh process with one torch thread, as a worker runs: the preset's SAC (Stump
Tracks trivial: batch 1000, 400/300 networks, one gradient step per 10 env steps, 10^4 random start
steps; Sparse Goal Reaching: batch 512, 3 x 128 networks, one gradient step per 5 env steps, 10^3
random start steps) on contexts from the uniform initial distribution. Timed apart: the random start
steps, `--steps` learning steps after them, and `--eval-rounds` steps of the preset's evaluation tasks
(Stump Tracks: the 100 test tasks; SGR: 200 feasible target goals) played as an evaluation plays them
(one batched prediction, then one env step each). First one process alone, then two at once (what a
sweep runs on this 2-core machine). From the side-by-side rates follows the largest budget, in epochs
of the preset's steps (5·10^4; SGR 10^4), at which two runs finish within `--margin` of the time given
by `--minutes`, counting a worst-case evaluation (every task to the horizon) at each of the preset's
evaluation epochs: the margin (20 % by default) is for a slower machine on the day (the same sweep ran
1.5x slower in one session than in another) and for the rates falling as episodes grow; the result
says how it was computed. The teacher's own CPU (CP-DRL's ensembles) is not in it.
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

PRESETS = ("stump_tracks_trivial", "sparse_goal_reaching")  # the SAC presets measured (the first by default)


def measure(steps: int, eval_rounds: int, seed: int, preset_name: str = PRESETS[0]) -> dict[str, Any]:
    """Rates of one SAC student in this process (run in a fresh one: imports and threads as a worker)."""
    import gymnasium as gym
    import torch

    import student_worker.envs  # noqa: F401  (registers the environments)
    from protocol.presets import get_preset
    from student_worker.contextual import recording
    from student_worker.training import Student

    torch.set_num_threads(1)
    base = get_preset(preset_name)
    starts = base.sac.learning_starts
    preset = replace(base, epoch_steps=starts + steps)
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
    # Evaluation steps as evaluate_actor_on_contexts plays them: the evaluation tasks side by side, one
    # batched prediction per step; an episode that ends starts again, so all of them run.
    tasks = preset.sample_evaluation(preset.eval_episodes, np.random.default_rng(seed))
    envs = [gym.make(preset.env_id) for _ in tasks]
    observations = np.stack([env.reset(seed=i, options={"context": c})[0]
                             for i, (env, c) in enumerate(zip(envs, tasks))])
    began = time.perf_counter()
    for _ in range(eval_rounds):
        actions, _ = model.predict(observations, deterministic=preset.eval_deterministic)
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


def in_processes(count: int, steps: int, eval_rounds: int, preset_name: str = PRESETS[0]) -> list[dict[str, Any]]:
    with multiprocessing.get_context("spawn").Pool(count) as pool:
        return pool.starmap(measure, [(steps, eval_rounds, seed, preset_name) for seed in range(1, count + 1)])


def evaluations(preset_name: str, epochs: int) -> int:
    """How many evaluations a run of `epochs` plays: every eval_every epochs from epoch 0, and one at the
    end with eval_at_end (Stump Tracks: epochs + 1; Sparse Goal Reaching: one per 10 epochs)."""
    from protocol.presets import get_preset

    preset = get_preset(preset_name)
    return len(range(0, epochs, preset.eval_every)) + int(preset.eval_at_end)


def budget(side_by_side: list[dict[str, Any]], minutes: float, margin: float,
           preset_name: str = PRESETS[0]) -> dict[str, Any]:
    """The most epochs of the preset's epoch_steps two runs side by side finish in `margin * minutes`, at
    the slower run's rates, with a worst-case evaluation (every task to the horizon) at each of the
    preset's evaluation epochs (Stump Tracks: after every epoch and one before the first)."""
    from protocol.presets import get_preset

    preset = get_preset(preset_name)
    epoch_steps, tasks, horizon = preset.epoch_steps, preset.eval_episodes, preset.max_episode_steps
    slow = min(side_by_side, key=lambda r: r["learning_steps_per_s"])
    eval_worst_s = tasks * horizon / slow["eval_steps_per_s"]

    def run_s(epochs: int) -> float:
        learning = epochs * epoch_steps - slow["random_start_steps"]
        return (slow["random_start_s"] + learning / slow["learning_steps_per_s"]
                + evaluations(preset_name, epochs) * eval_worst_s)

    epochs = 1
    while run_s(epochs + 1) <= margin * minutes * 60:
        epochs += 1
    return {
        "preset": preset_name, "minutes": minutes, "margin": margin, "epoch_steps": epoch_steps, "epochs": epochs,
        "total_steps": epochs * epoch_steps,
        "expected_run_minutes": run_s(epochs) / 60, "worst_case_evaluation_s": eval_worst_s,
        "rule": f"slowest side-by-side run: random start + learning steps at its rate + the preset's "
                f"evaluations of {tasks} tasks x {horizon} steps at its evaluation rate, within margin x minutes",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="learning steps timed after the random start")
    parser.add_argument("--eval-rounds", type=int, default=100, help="steps of the 100 evaluation tasks timed")
    parser.add_argument("--minutes", type=float, default=150.0, help="wall time allowed for two runs side by side")
    parser.add_argument("--margin", type=float, default=0.8, help="share of --minutes the expected run time may use")
    parser.add_argument("--preset", choices=PRESETS, default=PRESETS[0], help="the SAC preset measured")
    args = parser.parse_args()
    where = machine()
    alone = in_processes(1, args.steps, args.eval_rounds, args.preset)
    print(f"alone: {alone[0]['learning_steps_per_s']:.0f} learning steps/s, "
          f"{alone[0]['eval_steps_per_s']:.0f} eval steps/s")
    both = in_processes(2, args.steps, args.eval_rounds, args.preset)
    rates = ", ".join(f"{r['learning_steps_per_s']:.0f}" for r in both)
    print(f"two side by side: {rates} learning steps/s")
    plan = budget(both, args.minutes, args.margin, args.preset)
    print(f"largest budget for two runs in {args.margin:.0%} of {args.minutes:.0f} min: {plan['epochs']} epochs "
          f"of {plan['epoch_steps']} steps ({plan['total_steps']} steps, "
          f"~{plan['expected_run_minutes']:.0f} min per run)")
    where["loadavg_after"] = list(os.getloadavg())
    name = "sac_speed.json" if args.preset == PRESETS[0] else f"sac_speed_{args.preset}.json"
    path = write(name, {"machine": where, "alone": alone, "side_by_side": both, "budget": plan})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
