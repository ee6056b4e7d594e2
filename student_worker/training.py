"""One student: an environment and an SB3 learner fed contexts by a source, reporting to a sink.

The same loop runs in-process (source and sink wired to a curriculum) and in a worker process (wired
to Zenoh): the learner cannot tell, which is what lets the two be compared bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import student_worker.envs  # noqa: F401  (registers the environments)
from protocol.presets import Preset
from student_worker.contextual import ContextSource, ContextualRecorder, EpisodeSink, TruncationAsTermination
from student_worker.evaluation import EvaluationResult, evaluate_policy_on_contexts
from student_worker.learners import make_ppo, make_sac

EvaluationSink = Callable[[int, int, EvaluationResult], None]  # (epoch, env_steps, result)
LearnerFactory = Callable[[VecEnv, Preset, int, int], BaseAlgorithm]  # (env, preset, seed, total_steps)


def _ppo(env: VecEnv, preset: Preset, seed: int, total_steps: int) -> BaseAlgorithm:
    return make_ppo(env, preset.ppo, seed)


def _sac(env: VecEnv, preset: Preset, seed: int, total_steps: int) -> BaseAlgorithm:
    # SAC collects train_freq steps at a time: any other epoch length would overrun each epoch
    if preset.epoch_steps % preset.sac.train_freq:
        raise ValueError(
            f"preset {preset.name!r}: epoch_steps {preset.epoch_steps} is not a multiple of sac.train_freq {preset.sac.train_freq}"
        )
    return make_sac(env, preset.sac, seed, total_steps)


LEARNERS: dict[str, LearnerFactory] = {"ppo": _ppo, "sac": _sac}


def silenced(model: BaseAlgorithm) -> BaseAlgorithm:
    """A logger that writes nowhere: without one, every `learn()` call makes SB3 create an empty
    SB3-<timestamp> folder in the temporary directory (one per epoch per run)."""
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


@dataclass(frozen=True)
class StudentSeeds:
    """All of a student's seeds, derived from the run's one seed."""

    learner: int  # SB3's seed: policy init, action noise, and the env's reset seed
    evaluation: int

    @classmethod
    def from_run_seed(cls, seed: int) -> "StudentSeeds":
        learner, evaluation = (
            int(s.generate_state(1)[0]) for s in np.random.SeedSequence([seed, 0x57D]).spawn(2)
        )
        return cls(learner, evaluation)


class Student:
    """Trains one learner for a number of epochs, evaluating every `eval_every` epochs from epoch 0.

    `total_epochs` is the run's length: SAC's replay buffer is capped at total_epochs * epoch_steps.
    """

    def __init__(
        self,
        preset: Preset,
        seed: int,
        next_context: ContextSource,
        on_episode: EpisodeSink,
        on_evaluation: EvaluationSink | None = None,
        *,
        total_epochs: int,
    ) -> None:
        if preset.learner not in LEARNERS:
            raise ValueError(f"preset {preset.name!r} asks for learner {preset.learner!r}; known: {sorted(LEARNERS)}")
        self.preset = preset
        self.seeds = StudentSeeds.from_run_seed(seed)
        self.on_evaluation = on_evaluation
        env: gym.Env = ContextualRecorder(gym.make(preset.env_id), next_context, on_episode, preset.gamma)
        if preset.learner == "ppo" and not preset.ppo.bootstrap_timeouts:
            env = TruncationAsTermination(env)
        self.vec_env = DummyVecEnv([lambda: env])
        total_steps = total_epochs * preset.epoch_steps
        self.model = silenced(LEARNERS[preset.learner](self.vec_env, preset, self.seeds.learner, total_steps))
        self.epoch = 0

    def restore(self, model_path: Path, epoch: int) -> None:
        """Continue from a checkpoint taken after `epoch` epochs (SAC's replay buffer is not in it)."""
        self.model = silenced(type(self.model).load(model_path, env=self.vec_env, device="cpu"))
        self.epoch = epoch

    def evaluate(self, epoch: int) -> EvaluationResult:
        """The preset's protocol on fresh evaluation contexts, with RNGs of its own (never the run's)."""
        rng = np.random.default_rng([self.seeds.evaluation, epoch])
        contexts = self.preset.sample_evaluation(self.preset.eval_episodes, rng)
        return evaluate_policy_on_contexts(
            self.model,
            lambda: gym.make(self.preset.env_id),
            contexts,
            self.preset.gamma,
            self.preset.eval_deterministic,
            seed=int(rng.integers(2**31)),
        )

    def train(self, until_epoch: int) -> None:
        """Train until `until_epoch` epochs are done (from wherever a restore left the student), then,
        with `eval_at_end`, evaluate the final policy (a restart after it evaluates it again)."""
        while self.epoch < until_epoch:
            if self.epoch % self.preset.eval_every == 0:
                self._report_evaluation()
            self.model.learn(self.preset.epoch_steps, reset_num_timesteps=False)
            self.epoch += 1
        if self.preset.eval_at_end:
            self._report_evaluation()

    def _report_evaluation(self) -> None:
        if self.on_evaluation is not None:
            self.on_evaluation(self.epoch, self.model.num_timesteps, self.evaluate(self.epoch))
