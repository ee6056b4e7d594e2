"""make_sac (the paper's SAC table on SB3 2.x) and the Student running SAC on Stump Tracks."""
from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
from torch import nn

import student_worker.envs  # noqa: F401  (registers cpdrl/StumpTracks-v0)
from protocol.episode import Episode
from protocol.presets import STUMP_TRACKS_TRIVIAL, SACSettings, stump_tracks_test_set
from student_worker.contextual import recording
from student_worker.envs import STUMP_TRACKS_ID
from student_worker.learners import make_sac
from student_worker.training import Student

TINY = replace(
    STUMP_TRACKS_TRIVIAL,
    sac=replace(STUMP_TRACKS_TRIVIAL.sac, learning_starts=100, batch_size=64),
    epoch_steps=300,
)


def linear_shapes(module: nn.Module) -> list[tuple[int, int]]:
    return [(m.in_features, m.out_features) for m in module.modules() if isinstance(m, nn.Linear)]


def test_make_sac_has_the_papers_settings():
    model = make_sac(gym.make(STUMP_TRACKS_ID), SACSettings(), seed=0, total_steps=5_000)
    assert (model.gamma, model.batch_size, model.tau, model.learning_starts) == (0.99, 1000, 0.005, 10_000)
    assert model.learning_rate == 1e-3
    assert all(g["lr"] == 1e-3 for opt in (model.actor.optimizer, model.critic.optimizer) for g in opt.param_groups)
    assert model.train_freq == TrainFreq(10, TrainFrequencyUnit.STEP) and model.gradient_steps == 1
    # a fixed entropy coefficient: nothing learns it
    assert model.ent_coef_optimizer is None and model.log_ent_coef is None
    assert model.ent_coef_tensor.item() == pytest.approx(0.005)
    assert model.replay_buffer.buffer_size == 5_000  # capped at the run's total steps
    assert str(model.device) == "cpu"
    policy = model.policy
    assert linear_shapes(policy.actor.latent_pi) == [(24, 400), (400, 300)]
    assert linear_shapes(policy.actor.mu) == [(300, 4)] and linear_shapes(policy.actor.log_std) == [(300, 4)]
    assert sum(isinstance(m, nn.ReLU) for m in policy.actor.latent_pi.modules()) == 2
    assert policy.critic.n_critics == 2 and policy.critic_target is not None
    for q_net in policy.critic.q_networks:
        assert linear_shapes(q_net) == [(28, 400), (400, 300), (300, 1)]


def test_buffer_keeps_the_smaller_of_setting_and_run():
    settings = replace(SACSettings(), buffer_size=1_000)
    assert make_sac(gym.make(STUMP_TRACKS_ID), settings, seed=0, total_steps=5_000).replay_buffer.buffer_size == 1_000


def test_unknown_learner_and_ragged_epoch_rejected():
    with pytest.raises(ValueError, match="learner"):
        Student(replace(TINY, learner="dqn"), 0, recording(lambda: np.zeros(2), None, 0.99), total_epochs=1)
    with pytest.raises(ValueError, match="train_freq"):
        Student(replace(TINY, epoch_steps=305), 0, recording(lambda: np.zeros(2), None, 0.99), total_epochs=1)


@pytest.mark.slow
def test_tiny_sac_student_learns_and_reports():
    contexts: list[np.ndarray] = []
    episodes: list[tuple[np.ndarray, Episode]] = []
    evaluations = []
    rng = np.random.default_rng(0)

    def next_context() -> np.ndarray:
        contexts.append(TINY.context_space.uniform(1, rng)[0])
        return contexts[-1]

    preset = replace(TINY, eval_episodes=2, eval_every=2, sample_evaluation=lambda n, rng: stump_tracks_test_set()[:n])
    student = Student(
        preset, 0, recording(next_context, lambda c, e: episodes.append((c, e)), preset.gamma),
        lambda epoch, steps, result: evaluations.append((epoch, steps, result)), total_epochs=2,
    )
    assert isinstance(student.model, SAC) and student.model.replay_buffer.buffer_size == 600
    student.train(2)
    assert student.model.num_timesteps == 600  # the second epoch continued the first
    assert student.model._n_updates > 0
    assert episodes and len(contexts) == len(episodes) + 1  # no extra reset at the epoch boundary
    assert sum(e.length for _, e in episodes) <= 600
    for (context, episode), drawn in zip(episodes, contexts):
        np.testing.assert_array_equal(context, drawn)
        assert episode.states.shape == (episode.length, 24) and episode.actions.shape == (episode.length, 4)
    # epoch 0, then the end of the last epoch (the BW protocol tests at every epoch end); deterministic
    assert [(epoch, steps) for epoch, steps, _ in evaluations] == [(0, 0), (2, 600)]
    assert all(result.undiscounted_returns.shape == (2,) for _, _, result in evaluations)

