"""`cpdrl eval RUN_DIR`: a run's latest student checkpoint on its preset's evaluation contexts."""
from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

import student_worker.envs  # noqa: F401  (registers the environments)
from protocol.runspec import RunSpec
from student_worker.checkpoints import LEARNER
from student_worker.evaluation import EvaluationResult, evaluate_policy_on_contexts
from student_worker.learner_state import CheckpointRefused, load_learner_bytes
from student_worker.training import LEARNERS


def evaluate_run(run_dir: Path, episodes: int | None, seed: int) -> tuple[RunSpec, EvaluationResult]:
    config_file, model_file = run_dir / "config.json", run_dir / "student" / LEARNER
    for path in (config_file, model_file):
        if not path.exists():
            raise SystemExit(f"cpdrl eval: {path} does not exist (give a run directory of a job's out folder)")
    spec = RunSpec.from_config(json.loads(config_file.read_text())["config"])
    preset = spec.resolved_preset()
    # A learner built afresh from the preset, then given the checkpoint's parameters (never unpickled).
    model = LEARNERS[preset.learner](DummyVecEnv([lambda: gym.make(preset.env_id)]), preset, spec.seed,
                                     preset.epoch_steps)
    try:
        load_learner_bytes(model_file.read_bytes(), model)
    except CheckpointRefused as error:
        raise SystemExit(f"cpdrl eval: {model_file}: {error}") from None
    rng = np.random.default_rng(seed)
    contexts = preset.sample_evaluation(episodes or preset.eval_episodes, rng)
    result = evaluate_policy_on_contexts(
        model, lambda: gym.make(preset.env_id), contexts, preset.gamma, preset.eval_deterministic, seed=seed
    )
    return spec, result
