"""Sparse Goal Reaching (SGR): a point in a square maze around a square wall, to be steered to a goal.

What the CP-DRL paper's SGR figure ran: the CP-DRL repository's `pointmass/deep_sprl/environments/maze.py`
(`Maze-v1`, registered with a 200-step TimeLimit; the same code as psclklnk/currot's
`deep_sprl/environments/maze.py`, reformatted). The paper's appendix "When Causal Signals Fail" describes
it; where the two differ this follows the code, except for the action rule (docs/ALGORITHM_BASELINES.md,
Sparse Goal Reaching):

* state [x, y] in [-7, 7]^2, the open square (-5, 5)^2 a wall; the start uniform in [-7, -5]^2;
* action a in [-1, 1]^2 (clipped, as the appendix says), moved by 0.3 * a / max(1, ||a||);
* a move is clipped to [-7, 7]^2, and a move into the wall is stopped at the wall's face on each axis that
  crossed it (`_project_back`: the point slides along the wall instead of going through);
* context c = [x_goal, y_goal, tolerance]: success when ||goal - new position|| < tolerance, which ends the
  episode; the reward is 0 at that step and -1 at every other (the code's; the paper says +1 at the goal).

The context is set per episode through reset(options={"context": c}) and appended to the observation, as
the reference's BaseWrapper(context_visible=True) does. info["state"] is the raw [x, y] (what the episode
recorder stores and CP-DRL's ensembles model), info["success"] the success flag.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

OUTER = 7.0  # the outer wall: positions stay in [-7, 7]^2
INNER = 5.0  # the central wall: the open square (-5, 5)^2
START_LOW, START_HIGH = -7.0, -5.0  # initial position uniform in [-7, -5]^2 (the bottom-left corridor)
MAX_STEP = 0.3  # the longest move of one step (`max_step`)
ACTION_LIMIT = 1.0
HORIZON = 200  # the registration's max_episode_steps (Maze-v1)
EASY_CONTEXT = (0.0, 0.0, 18.0)  # every position lies within 18 of the centre: success at the first step


def validate_context(context: Any) -> tuple[float, float, float]:
    """Reject malformed contexts up front: a tolerance <= 0 could never be met."""
    array = np.asarray(context, dtype=np.float64)
    if array.shape != (3,):
        raise ValueError(
            f"Sparse Goal Reaching context must have shape (3,) = [x_goal, y_goal, tolerance], got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(f"Sparse Goal Reaching context must be finite, got {array.tolist()}")
    if array[2] <= 0.0:
        raise ValueError(f"Sparse Goal Reaching tolerance must be > 0, got {array[2]}")
    return float(array[0]), float(array[1]), float(array[2])


def move(old: tuple[float, float], action: Sequence[float]) -> tuple[float, float]:
    """One step of the maze from position `old` under `action` (the appendix's rule, then _project_back)."""
    ax = min(max(float(action[0]), -ACTION_LIMIT), ACTION_LIMIT)
    ay = min(max(float(action[1]), -ACTION_LIMIT), ACTION_LIMIT)
    scale = MAX_STEP / max(1.0, math.hypot(ax, ay))
    x = min(max(old[0] + scale * ax, -OUTER), OUTER)
    y = min(max(old[1] + scale * ay, -OUTER), OUTER)
    if -INNER < x < INNER and -INNER < y < INNER:  # into the wall: back onto the face of each axis crossed
        new = [x, y]
        for axis, was in enumerate(old):
            if was <= -INNER < new[axis]:
                new[axis] = -INNER
            elif was >= INNER > new[axis]:
                new[axis] = INNER
        x, y = new
    return x, y


class SparseGoalReachingEnv(gym.Env):
    """Observation [x, y, x_goal, y_goal, tolerance] (float32); action a in [-1, 1]^2.

    Terminates on success; the 200-step horizon is the TimeLimit of the registration. The only randomness
    is the start position, from the env's np_random (seeded through reset(seed=...)).
    """

    metadata = {"render_modes": []}

    def __init__(self, default_context: Sequence[float] = EASY_CONTEXT) -> None:
        self.default_context = validate_context(default_context)
        self.action_space = spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, shape=(2,), dtype=np.float32)
        inf = np.inf
        self.observation_space = spaces.Box(
            low=np.array([-OUTER, -OUTER, -inf, -inf, 0.0], dtype=np.float32),
            high=np.array([OUTER, OUTER, inf, inf, inf], dtype=np.float32),
            dtype=np.float32,
        )
        self.context = self.default_context
        self._state = (START_LOW, START_LOW)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options is not None and "context" in options:
            self.context = validate_context(options["context"])
        else:
            self.context = self.default_context
        x, y = self.np_random.uniform(START_LOW, START_HIGH, size=2).tolist()
        self._state = (x, y)
        return self._observation(), {"state": np.array(self._state)}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._state = move(self._state, action)
        x_goal, y_goal, tolerance = self.context
        success = math.hypot(x_goal - self._state[0], y_goal - self._state[1]) < tolerance
        info = {"state": np.array(self._state), "success": success}
        return self._observation(), 0.0 if success else -1.0, success, False, info

    def _observation(self) -> np.ndarray:
        return np.array((*self._state, *self.context), dtype=np.float32)
