"""ContextualRecorder: context from the teacher side, aligned episodes, reported before auto-reset."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import student_worker.envs  # noqa: F401  (registers cpdrl/PointMass-v0)
from protocol.episode import Episode, discounted_sum
from student_worker.contextual import ContextualRecorder
from student_worker.envs import POINT_MASS_ID

GAMMA = 0.95
CONTEXTS = [np.array([3.0, 0.5]), np.array([0.0, 8.0]), np.array([-3.0, 0.5]), np.array([1.0, 4.0])]


def test_recorder_in_a_vector_env():
    events: list[str] = []
    episodes: list[tuple[np.ndarray, Episode]] = []
    queue = list(CONTEXTS)

    def next_context() -> np.ndarray:
        events.append("context")
        return queue.pop(0)

    def on_episode(context: np.ndarray, episode: Episode) -> None:
        events.append("episode")
        episodes.append((context, episode))

    recorder = ContextualRecorder(gym.make(POINT_MASS_ID), next_context, on_episode, GAMMA)
    venv = DummyVecEnv([lambda: recorder])
    venv.seed(5)
    obs = venv.reset()
    step_obs, step_rewards, observed_contexts = [[obs[0]]], [[]], [obs[0][4:]]
    rng = np.random.default_rng(0)
    while len(episodes) < 3:
        action = rng.uniform(-15.0, 15.0, size=(1, 2)).astype(np.float32)
        action[0, 1] = -20.0  # out of bounds: the recorder must keep the clipped action
        obs, rewards, dones, infos = venv.step(action)
        step_rewards[-1].append(float(rewards[0]))
        if dones[0]:
            step_obs[-1].append(infos[0]["terminal_observation"])
            step_obs.append([obs[0]])
            step_rewards.append([])
            observed_contexts.append(obs[0][4:])
        else:
            step_obs[-1].append(obs[0])

    # one report per episode, each before the auto-reset that asks for the next context
    assert events == ["context", "episode"] * 3 + ["context"]
    for k, (context, episode) in enumerate(episodes):
        np.testing.assert_array_equal(context, CONTEXTS[k])
        np.testing.assert_array_equal(episode.context, CONTEXTS[k])
        np.testing.assert_array_equal(observed_contexts[k], CONTEXTS[k].astype(np.float32))
        T = episode.length
        assert episode.states.shape == (T, 4) and episode.next_states.shape == (T, 4)
        assert episode.actions.shape == (T, 2) and episode.dones.shape == (T,)
        assert episode.states.dtype == episode.actions.dtype == episode.rewards.dtype == np.float32
        np.testing.assert_array_equal(episode.states[0], [0.0, 0.0, 3.0, 0.0])
        np.testing.assert_array_equal(episode.next_states[:-1], episode.states[1:])
        np.testing.assert_array_equal(episode.next_states, np.stack(step_obs[k][1:])[:, :4])
        assert np.all(episode.actions[:, 1] == -10.0) and np.all(np.abs(episode.actions) <= 10.0)
        np.testing.assert_allclose(episode.rewards, step_rewards[k], rtol=1e-6)
        assert isinstance(episode.discounted_return, float)
        # DummyVecEnv hands out float32 rewards; the recorder's returns use the env's float64 ones
        assert episode.discounted_return == pytest.approx(discounted_sum(np.asarray(step_rewards[k]), GAMMA), rel=1e-6)
        assert episode.undiscounted_return == pytest.approx(sum(step_rewards[k]), rel=1e-6)
        assert not episode.dones[:-1].any()
    crashed, truncated = episodes[0][1], episodes[1][1]  # narrow gate at 3 vs the wide gate
    assert crashed.dones[-1] and crashed.length < 100 and crashed.next_states[-1, 1:].tolist() == [0, 0, 0]
    assert not truncated.dones[-1] and truncated.length == 100


def test_returns_are_float64_from_the_env_rewards():
    episodes: list[Episode] = []
    recorder = ContextualRecorder(
        gym.make(POINT_MASS_ID), lambda: np.array([3.0, 0.5]), lambda c, e: episodes.append(e), GAMMA
    )
    recorder.reset(seed=1)
    rewards, terminated = [], False
    while not terminated:
        _, reward, terminated, truncated, info = recorder.step(np.array([0.0, -10.0], dtype=np.float32))
        rewards.append(reward)
        assert not truncated
    (episode,) = episodes
    assert episode.discounted_return == discounted_sum(np.asarray(rewards), GAMMA)
    assert episode.undiscounted_return == float(np.sum(rewards))
    assert episode.success is info["success"] is False


def test_recorder_without_sink():
    recorder = ContextualRecorder(gym.make(POINT_MASS_ID), lambda: np.array([0.0, 8.0]), None, GAMMA)
    obs, info = recorder.reset(seed=0)
    np.testing.assert_array_equal(obs[4:], [0.0, 8.0])
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = recorder.step(np.zeros(2, dtype=np.float32))
    assert truncated and not terminated


def test_truncation_as_termination_hides_the_time_limit_from_the_learner_only():
    import gymnasium as gym

    from student_worker.contextual import ContextualRecorder, TruncationAsTermination

    episodes = []
    recorder = ContextualRecorder(gym.make("cpdrl/PointMass-v0"), lambda: np.array([0.0, 8.0]),
                                  lambda c, e: episodes.append(e), gamma=0.95)
    env = TruncationAsTermination(recorder)
    env.reset(seed=0)
    for _ in range(100):
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
    assert terminated and not truncated  # the learner sees an end it cannot bootstrap past
    assert episodes[0].length == 100 and not episodes[0].dones.any()  # the record keeps the truth
