"""One finished episode as the student reports it and the teacher consumes it."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from protocol.policy import PolicySnapshot

RETURN_KINDS = ("discounted", "undiscounted", "success")  # what Episode.performance knows


@dataclass
class Episode:
    """A finished episode with its whole trajectory, aligned as (s_t, a_t, r_t, s_{t+1}, done_t).

    `states` hold the environment's own state without the context (Point Mass: [x, vx, y, vy]);
    CP-DRL's ensembles model those, never the context the policy also sees.
    """

    context: np.ndarray  # [d]
    states: np.ndarray  # [T, state_dim], s_0 .. s_{T-1}
    actions: np.ndarray  # [T, action_dim], the executed (clipped) actions
    rewards: np.ndarray  # [T]
    next_states: np.ndarray  # [T, state_dim], s_1 .. s_T
    dones: np.ndarray  # [T] bool, true only at a termination (not at a time-limit truncation)
    discounted_return: float
    undiscounted_return: float
    success: bool
    # Learner signals a curriculum asked for, one value per step (e.g. PLR's V(s_t)); most need none.
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    # The learner's policy when it changed since the worker's last episode (VDS asks for it); else None.
    policy: PolicySnapshot | None = None

    @property
    def length(self) -> int:
        return int(self.rewards.shape[0])

    def performance(self, return_kind: str) -> float:
        """The return CURROT sees: discounted in Point Mass, undiscounted in BipedalWalker, and in Sparse
        Goal Reaching "success": 1.0 if the episode succeeded, else 0.0. That is the reference's
        undiscounted return of the maze's info["reward"] (1 at the goal, which ends the episode, 0 before),
        not of the env's own reward (-1 per step), which SAC learns from."""
        if return_kind == "discounted":
            return float(self.discounted_return)
        if return_kind == "undiscounted":
            return float(self.undiscounted_return)
        if return_kind == "success":
            return 1.0 if self.success else 0.0
        raise ValueError(f"return_kind must be one of {RETURN_KINDS}, not {return_kind!r}")


def discounted_sum(rewards: np.ndarray, gamma: float) -> float:
    """sum_t gamma^t r_t, accumulated backwards in float64."""
    total = 0.0
    for r in np.asarray(rewards, dtype=np.float64)[::-1]:
        total = float(r) + gamma * total
    return total
