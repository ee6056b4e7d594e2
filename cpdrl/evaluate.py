"""`cpdrl eval RUN_DIR`: a run's latest student checkpoint on its preset's evaluation contexts."""
from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO, SAC

import student_worker.envs  # noqa: F401  (registers the environments)
from protocol.runspec import RunSpec
from student_worker.evaluation import EvaluationResult, evaluate_policy_on_contexts

LEARNER_CLASSES = {"ppo": PPO, "sac": SAC}


def evaluate_run(run_dir: Path, episodes: int | None, seed: int) -> tuple[RunSpec, EvaluationResult]:
    config_file, model_file = run_dir / "config.json", run_dir / "student" / "model.zip"
    for path in (config_file, model_file):
        if not path.exists():
            raise SystemExit(f"cpdrl eval: {path} does not exist (give a run directory of a job's out folder)")
    spec = RunSpec.from_config(json.loads(config_file.read_text())["config"])
    preset = spec.resolved_preset()
    model = LEARNER_CLASSES[preset.learner].load(model_file, device="cpu")
    rng = np.random.default_rng(seed)
    contexts = preset.sample_evaluation(episodes or preset.eval_episodes, rng)
    result = evaluate_policy_on_contexts(
        model, lambda: gym.make(preset.env_id), contexts, preset.gamma, preset.eval_deterministic, seed=seed
    )
    return spec, result
