"""A small learner policy for the tests of the messages and sessions that carry one (VDS's)."""
from __future__ import annotations

import numpy as np

from protocol.policy import PolicySnapshot


def policy(hidden: tuple[int, ...] = (8, 8), obs_dim: int = 6, actions: int = 2) -> PolicySnapshot:
    """A float32 Gaussian MLP policy of the given hidden widths, weights drawn from a fixed seed."""
    rng = np.random.default_rng(len(hidden))
    sizes = [obs_dim, *hidden, actions]
    return PolicySnapshot(
        weights=[rng.standard_normal((o, i)).astype(np.float32) for i, o in zip(sizes, sizes[1:])],
        biases=[rng.standard_normal(o).astype(np.float32) for o in sizes[1:]], activation="tanh",
        log_std=np.full(actions, -0.5, np.float32), action_low=np.full(actions, -10.0, np.float32),
        action_high=np.full(actions, 10.0, np.float32))
