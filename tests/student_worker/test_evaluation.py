"""Batched evaluation: deterministic under its seed, invisible to the training run."""
from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch

import student_worker.envs  # noqa: F401  (registers cpdrl/PointMass-v0)
from protocol.episode import discounted_sum
from protocol.presets import PPOSettings
from student_worker.envs import POINT_MASS_ID
from student_worker.evaluation import evaluate_policy_on_contexts
from student_worker.learners import make_ppo

SMALL = replace(PPOSettings(), n_steps=64, batch_size=32, n_epochs=2, trunk=(32, 32))
CONTEXTS = np.array([[3.0, 0.5], [-3.0, 0.5], [0.0, 8.0], [1.0, 3.0]])
GAMMA = 0.95


def make_env() -> gym.Env:
    return gym.make(POINT_MASS_ID)


def evaluate(model, seed: int, deterministic: bool = False):
    return evaluate_policy_on_contexts(model, make_env, CONTEXTS, GAMMA, deterministic, seed)


def test_deterministic_under_seed_and_rng_isolated():
    model = make_ppo(make_env(), SMALL, seed=0)
    torch_state, numpy_state = torch.get_rng_state(), np.random.get_state()
    first, again, other = evaluate(model, seed=1), evaluate(model, seed=1), evaluate(model, seed=2)
    assert torch.equal(torch.get_rng_state(), torch_state)
    after = np.random.get_state()
    assert after[0] == numpy_state[0] and np.array_equal(after[1], numpy_state[1]) and after[2:] == numpy_state[2:]
    np.testing.assert_array_equal(first.discounted_returns, again.discounted_returns)
    np.testing.assert_array_equal(first.successes, again.successes)
    assert not np.array_equal(first.discounted_returns, other.discounted_returns)
    assert first.discounted_returns.shape == first.undiscounted_returns.shape == first.successes.shape == (4,)
    assert first.successes.dtype == bool
    assert first.mean_discounted == float(first.discounted_returns.mean())
    assert np.all(first.undiscounted_returns >= first.discounted_returns)


def test_matches_a_single_episode_run():
    """Lockstep batching must give the same episodes as running each context on its own."""
    model = make_ppo(make_env(), SMALL, seed=0)
    batched = evaluate(model, seed=4, deterministic=True)
    seeds = np.random.SeedSequence(4).generate_state(len(CONTEXTS))
    for i, (context, seed) in enumerate(zip(CONTEXTS, seeds)):
        env = make_env()
        obs, _ = env.reset(seed=int(seed), options={"context": context})
        rewards, done = [], False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            rewards.append(reward)
            done = terminated or truncated
        # a batched matmul is not bitwise equal to a single-row one: equal up to float rounding
        assert batched.discounted_returns[i] == pytest.approx(discounted_sum(np.asarray(rewards), GAMMA), rel=1e-6)


def train(evaluate_in_between: bool) -> dict[str, torch.Tensor]:
    model = make_ppo(make_env(), SMALL, seed=3)
    model.learn(64)
    if evaluate_in_between:
        evaluate(model, seed=9)
    model.learn(64, reset_num_timesteps=False)
    return model.policy.state_dict()


def test_training_unchanged_by_evaluation():
    with_evaluation, without = train(True), train(False)
    assert with_evaluation.keys() == without.keys()
    for name in without:
        assert torch.equal(with_evaluation[name], without[name]), name
