"""The SB3 learner's policy as plain arrays: what VDS's Q-targets and scores act with at the teacher."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from protocol.presets import POINT_MASS
from student_worker.contextual import recording
from student_worker.policy_export import gaussian_policy, on_change
from student_worker.training import Student

TINY = replace(POINT_MASS, ppo=replace(POINT_MASS.ppo, n_steps=128, batch_size=64, n_epochs=1), epoch_steps=128)


def student(preset=TINY, episodes: list | None = None, policy: bool = False) -> Student:
    rng = np.random.default_rng(0)
    sink = None if episodes is None else (lambda context, episode: episodes.append(episode))
    return Student(preset, 0, recording(lambda: preset.context_space.uniform(1, rng)[0], sink, preset.gamma),
                   total_epochs=4, policy=policy)


@pytest.mark.parametrize("shared_trunk", [True, False])
def test_the_exported_policy_is_the_learners_gaussian(shared_trunk):
    learner = student(replace(TINY, ppo=replace(TINY.ppo, shared_trunk=shared_trunk))).model
    snapshot = gaussian_policy(learner)
    assert len(snapshot.weights) == 4 and snapshot.activation == "tanh" and snapshot.obs_dim == 6
    assert snapshot.parameters == 34_178  # docs/PROTOCOL.md: 6 -> 128 -> 128 -> 128 -> 2
    obs = np.random.default_rng(1).uniform(-4, 4, (64, 6)).astype(np.float32)
    with torch.no_grad():
        distribution = learner.policy.get_distribution(torch.from_numpy(obs)).distribution
    np.testing.assert_allclose(snapshot.mean(obs), distribution.mean.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.exp(snapshot.log_std), distribution.stddev.numpy()[0], rtol=1e-6)
    wide = replace(snapshot, log_std=np.full(2, 5.0, np.float32))  # std 148: most draws clipped
    actions = wide.act(obs, np.random.default_rng(2))
    assert actions.shape == (64, 2) and np.abs(actions).max() == 10.0


def test_the_policy_is_sent_once_after_each_update():
    episodes: list = []
    trained = student(episodes=episodes, policy=True)
    hook = on_change(lambda: trained.model)
    assert hook() is not None and hook() is None
    trained.train(4)  # a PPO update every 128 steps: the policy rides on the first episode to end after it
    sent = [i for i, e in enumerate(episodes) if e.policy is not None]
    ends = np.cumsum([e.length for e in episodes])
    after_updates = [int(np.argmax(ends > k * TINY.epoch_steps)) for k in (1, 2, 3) if ends[-1] > k * TINY.epoch_steps]
    assert sent == [0, *after_updates] and len(sent) >= 3, (sent, ends)  # the initial policy, then one per update
    first, later = episodes[sent[0]].policy, episodes[sent[-1]].policy
    assert not np.array_equal(first.weights[-1], later.weights[-1])
    assert hook() is not None and hook() is None
    untouched = student(episodes=[], policy=False)
    untouched.train(1)
    assert untouched.vec_env.envs[0].get_wrapper_attr("policy_hook") is None


def test_a_policy_that_is_no_gaussian_mlp_is_refused():
    sac = replace(TINY, learner="sac", sac=replace(TINY.sac, learning_starts=10, train_freq=8))
    with pytest.raises(ValueError, match="not an unsquashed diagonal Gaussian"):
        gaussian_policy(student(sac).model)
