"""The contextual wrapper: takes each episode's context from the teacher side and records the episode.

reset() is where a worker waits for the next context (in-process, the callable pops from a queue);
step() hands the finished episode to on_episode before returning, so a curriculum is updated before a
vector env auto-resets and asks for the next context.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from protocol.episode import Episode, discounted_sum
from protocol.policy import PolicySnapshot

ContextSource = Callable[[], np.ndarray]
EpisodeSink = Callable[[np.ndarray, Episode], None]
EnvWrapper = Callable[[gym.Env], gym.Env]  # wraps a preset's raw env into one whose resets take dealt contexts
# (episode, observations o_0 .. o_T) -> {name: one float per step}: the learner signals a run's curriculum
# asks for (Welcome.signals), e.g. the learner's value estimates of the episode's observations.
SignalHook = Callable[[Episode, np.ndarray], dict[str, np.ndarray]]
# () -> the learner's policy if it changed since the hook last gave it, else None (Welcome.policy: VDS).
PolicyHook = Callable[[], PolicySnapshot | None]


class ContextualRecorder(gym.Wrapper):
    """Resets the inner env with next_context() and records (s_t, a_t, r_t, s_{t+1}, done_t).

    The inner env must accept reset(options={"context": c}) and put its raw state in info["state"]
    on reset and step, and its success flag in info["success"] on step.
    """

    def __init__(
        self, env: gym.Env, next_context: ContextSource, on_episode: EpisodeSink | None, gamma: float
    ) -> None:
        super().__init__(env)
        self._next_context = next_context
        self._on_episode = on_episode
        self.signals: SignalHook | None = None  # attached to each finished episode before it is handed on
        self.policy_hook: PolicyHook | None = None  # likewise
        self._gamma = gamma
        self._context = np.empty(0)
        self._state = np.empty(0)
        self._states: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._next_states: list[np.ndarray] = []
        self._observations: list[Any] = []

    @property
    def observations(self) -> np.ndarray:
        """What the learner saw in this episode so far, o_0 .. o_t (for learner signals such as V(o_t))."""
        return np.asarray(self._observations)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """The context always comes from next_context(); any other options pass through."""
        self._context = np.array(self._next_context(), dtype=np.float64)
        obs, info = self.env.reset(seed=seed, options={**(options or {}), "context": self._context})
        self._state = info["state"]
        self._states, self._actions, self._rewards, self._next_states = [], [], [], []
        self._observations = [obs]
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        space = self.action_space
        self._states.append(self._state)
        self._actions.append(np.clip(np.asarray(action, dtype=np.float64), space.low, space.high))
        self._rewards.append(float(reward))
        self._next_states.append(info["state"])
        self._observations.append(obs)
        self._state = info["state"]
        if (terminated or truncated) and self._on_episode is not None:
            episode = self._episode(bool(terminated), bool(info["success"]))
            if self.signals is not None:
                episode.signals = {
                    name: np.asarray(values, dtype=np.float64)
                    for name, values in self.signals(episode, self.observations).items()
                }
            if self.policy_hook is not None:
                episode.policy = self.policy_hook()
            self._on_episode(self._context, episode)
        return obs, reward, terminated, truncated, info

    def _episode(self, terminated: bool, success: bool) -> Episode:
        rewards = np.asarray(self._rewards, dtype=np.float64)
        dones = np.zeros(rewards.shape[0], dtype=bool)
        dones[-1] = terminated
        return Episode(
            context=self._context.copy(),
            states=np.asarray(self._states, dtype=np.float32),
            actions=np.asarray(self._actions, dtype=np.float32),
            rewards=rewards.astype(np.float32),
            next_states=np.asarray(self._next_states, dtype=np.float32),
            dones=dones,
            discounted_return=discounted_sum(rewards, self._gamma),
            undiscounted_return=float(rewards.sum()),
            success=success,
        )


def recording(next_context: ContextSource, on_episode: EpisodeSink | None, gamma: float) -> EnvWrapper:
    """The EnvWrapper of a learner fed by a context source and reporting to an episode sink."""
    return lambda env: ContextualRecorder(env, next_context, on_episode, gamma)


class TruncationAsTermination(gym.Wrapper):
    """What the learner sees when timeouts are not bootstrapped: a time-limit end looks terminal.

    Wraps the recorder from outside, so recorded episodes keep their true `dones`.
    """

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated or truncated, False, info
