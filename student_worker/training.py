"""One student: an environment and an SB3 learner fed contexts by a source, reporting to a sink.

The same loop runs in-process (source and sink wired to a curriculum) and in a worker process (wired
to Zenoh): the learner cannot tell, which is what lets the two be compared bit for bit.
"""
from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import student_worker.envs  # noqa: F401  (registers the environments)
from protocol.presets import Preset
from student_worker.contextual import EnvWrapper, SignalHook, TruncationAsTermination
from student_worker.evaluation import EvaluationResult, evaluate_protocol
from student_worker.learner_state import learner_bytes, load_learner_bytes
from student_worker.learners import make_ppo, make_sac
from student_worker.policy_export import on_change
from student_worker.seeds import StudentSeeds

EvaluationSink = Callable[[int, int, EvaluationResult], None]  # (epoch, env_steps, result)
LearnerFactory = Callable[[VecEnv, Preset, int, int], BaseAlgorithm]  # (env, preset, seed, total_steps)


def _ppo(env: VecEnv, preset: Preset, seed: int, total_steps: int) -> BaseAlgorithm:
    return make_ppo(env, preset.ppo, seed)


def _sac(env: VecEnv, preset: Preset, seed: int, total_steps: int) -> BaseAlgorithm:
    # SAC collects train_freq steps at a time: any other epoch length would overrun each epoch
    if preset.epoch_steps % preset.sac.train_freq:
        raise ValueError(
            f"preset {preset.name!r}: epoch_steps {preset.epoch_steps} is not a multiple of "
            f"sac.train_freq {preset.sac.train_freq}"
        )
    return make_sac(env, preset.sac, seed, total_steps)


LEARNERS: dict[str, LearnerFactory] = {"ppo": _ppo, "sac": _sac}


def value_estimates(model: BaseAlgorithm, observations: np.ndarray) -> np.ndarray:
    """V(o_t) of an actor-critic's value head (PPO), one per observation; no RNG is drawn."""
    if not hasattr(model.policy, "predict_values"):
        raise ValueError(f"{type(model).__name__} has no state-value function to estimate V(o_t) with")
    with torch.no_grad():
        tensor, _ = model.policy.obs_to_tensor(observations)
        return model.policy.predict_values(tensor).cpu().numpy().reshape(-1).astype(np.float64)


# What a curriculum may ask of the SB3 learner with every episode (Curriculum.signals), by name.
LEARNER_SIGNALS: dict[str, Callable[[BaseAlgorithm, np.ndarray], np.ndarray]] = {"value": value_estimates}


def silenced(model: BaseAlgorithm) -> BaseAlgorithm:
    """A logger that writes nowhere: without one, every `learn()` call makes SB3 create an empty
    SB3-<timestamp> folder in the temporary directory (one per epoch per run)."""
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


class Student:
    """Trains one learner for a number of epochs, evaluating every `eval_every` epochs from epoch 0.

    `total_epochs` is the run's length: SAC's replay buffer is capped at total_epochs * epoch_steps.
    """

    def __init__(
        self,
        preset: Preset,
        seed: int,
        wrap_env: EnvWrapper,
        on_evaluation: EvaluationSink | None = None,
        *,
        total_epochs: int,
        signals: tuple[str, ...] = (),
        policy: bool = False,
    ) -> None:
        """`wrap_env` turns the preset's env into one whose resets take dealt contexts and which reports
        every episode: contextual.recording(source, sink) in-process, a client.TeacherContexts in a worker.
        `signals`: the learner signals the run's curriculum asks for with every episode (LEARNER_SIGNALS);
        `policy`: whether it asks for the learner's policy, sent with the first episode after each update."""
        if preset.learner not in LEARNERS:
            raise ValueError(f"preset {preset.name!r} asks for learner {preset.learner!r}; known: {sorted(LEARNERS)}")
        self.preset = preset
        self.run_seed = seed
        self.seeds = StudentSeeds.from_run_seed(seed)
        self.on_evaluation = on_evaluation
        env: gym.Env = wrap_env(gym.make(preset.env_id))
        if signals:
            env.signals = self.signal_hook(signals)
        if policy:
            env.policy_hook = on_change(lambda: self.model)
        if preset.learner == "ppo" and not preset.ppo.bootstrap_timeouts:
            env = TruncationAsTermination(env)
        self.vec_env = DummyVecEnv([lambda: env])
        total_steps = total_epochs * preset.epoch_steps
        self.model = silenced(LEARNERS[preset.learner](self.vec_env, preset, self.seeds.learner, total_steps))
        self.epoch = 0

    def signal_hook(self, signals: tuple[str, ...]) -> SignalHook:
        """The hook computing the requested signals from this learner at each episode's end."""
        unknown = sorted(set(signals) - set(LEARNER_SIGNALS))
        if unknown:
            raise ValueError(f"the SB3 learner cannot provide the learner signals {unknown}; it provides "
                             f"{sorted(LEARNER_SIGNALS)}")
        return lambda episode, observations: {
            name: LEARNER_SIGNALS[name](self.model, observations[:-1]) for name in signals
        }

    def learner_state(self) -> bytes:
        """The learner now, parameters only (student_worker.learner_state): a checkpoint's bytes."""
        return learner_bytes(self.model, self.epoch)

    def restore(self, data: bytes) -> None:
        """Continue from a checkpoint's bytes (SAC's replay buffer is not in it); CheckpointRefused,
        with the learner unchanged, if they are not a checkpoint of this learner. The env is reset
        before the next step, as after SB3's own load."""
        self.epoch = load_learner_bytes(data, self.model)
        self.model._last_obs = None

    def evaluate(self, epoch: int) -> EvaluationResult:
        """The preset's protocol on fresh evaluation contexts, with RNGs of its own (never the run's)."""
        deterministic = self.preset.eval_deterministic
        return evaluate_protocol(
            lambda obs: self.model.predict(obs, deterministic=deterministic)[0], self.preset, self.run_seed, epoch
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
