"""make_ppo: the reference's shared actor-critic trunk on SB3 2.x, and a short learn."""
from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
from torch import nn

import student_worker.envs  # noqa: F401  (registers cpdrl/PointMass-v0)
from protocol.presets import PPOSettings
from student_worker.envs import POINT_MASS_ID
from student_worker.learners import SharedTrunk, make_ppo

SMALL = replace(PPOSettings(), n_steps=128, batch_size=64, n_epochs=2)


def test_shared_trunk_feeds_linear_heads():
    model = make_ppo(gym.make(POINT_MASS_ID), SMALL, seed=0)
    policy = model.policy
    assert isinstance(policy.features_extractor, SharedTrunk)
    assert policy.share_features_extractor
    assert policy.pi_features_extractor is policy.features_extractor is policy.vf_features_extractor
    assert len(policy.mlp_extractor.policy_net) == 0 and len(policy.mlp_extractor.value_net) == 0
    assert not list(policy.mlp_extractor.parameters())
    linears = [m for m in policy.features_extractor.modules() if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(6, 128), (128, 128), (128, 128)]
    assert sum(isinstance(m, nn.Tanh) for m in policy.features_extractor.modules()) == 3
    assert policy.action_net.in_features == 128 and policy.value_net.in_features == 128
    assert str(model.device) == "cpu"
    assert (model.gamma, model.gae_lambda, model.n_steps, model.batch_size) == (0.95, 0.99, 128, 64)


def test_separate_networks_when_not_shared():
    model = make_ppo(gym.make(POINT_MASS_ID), replace(SMALL, shared_trunk=False), seed=0)
    extractor = model.policy.mlp_extractor
    assert [m.out_features for m in extractor.policy_net if isinstance(m, nn.Linear)] == [128, 128, 128]
    assert [m.out_features for m in extractor.value_net if isinstance(m, nn.Linear)] == [128, 128, 128]
    assert all(isinstance(m, nn.Tanh) for m in extractor.policy_net[1::2])


def test_short_learn_runs():
    model = make_ppo(gym.make(POINT_MASS_ID), SMALL, seed=0)
    model.learn(256)
    assert model.num_timesteps == 256
