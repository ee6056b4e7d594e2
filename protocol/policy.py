"""A learner's stochastic policy as plain arrays: what VDS needs at the teacher, which never imports SB3.

VDS (docs/ALGORITHM_BASELINES.md) trains its Q-ensemble on targets Q(s', a') with a' drawn from the
learner's current policy, and scores candidate contexts with actions drawn from it too (the reference's
`learner.get_action`, SB3's `predict(deterministic=False)`). A diagonal-Gaussian MLP covers PPO's
policy: a' = clip(mean(o) + exp(log_std) * z, action_low, action_high), z ~ N(0, I), mean(o) the MLP.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ACTIVATIONS = ("tanh", "relu")  # applied after every layer but the last
MAX_POLICY_LAYERS = 8
MAX_POLICY_WIDTH = 1024
MAX_POLICY_PARAMETERS = 2**18  # weights and biases together: about 1 MB in float32


@dataclass(eq=False)
class PolicySnapshot:
    """mean(o) = W_L f(... f(W_1 o + b_1) ...) + b_L with f = `activation`; weights[i] is [out, in]."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    activation: str
    log_std: np.ndarray  # [a]
    action_low: np.ndarray  # [a]: actions are clipped to the learner's action space, as SB3's predict does
    action_high: np.ndarray  # [a]

    @property
    def obs_dim(self) -> int:
        return int(self.weights[0].shape[1])

    @property
    def parameters(self) -> int:
        return sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True))

    def mean(self, observations: np.ndarray) -> np.ndarray:
        """The Gaussian's mean for a batch [n, o] -> [n, a], in float32 as the learner computes it (and
        twice as fast as float64: VDS acts on some 10^5 observations an update)."""
        h = np.asarray(observations, dtype=np.float32)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ np.asarray(w, dtype=np.float32).T + np.asarray(b, dtype=np.float32)
            if i < last:
                h = np.tanh(h) if self.activation == "tanh" else np.maximum(h, np.float32(0.0))
        return h

    def act(self, observations: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Stochastic actions for a batch [n, o] -> [n, a], noise from `rng`, clipped to the action space."""
        mean = self.mean(observations)
        noise = rng.standard_normal(mean.shape, dtype=np.float32)
        actions = mean + np.exp(np.asarray(self.log_std, dtype=np.float32)) * noise
        return np.clip(actions, self.action_low, self.action_high).astype(np.float32)

    def to_arrays(self) -> dict[str, object]:
        """Plain types (lists of arrays, a string) for a curriculum's state_dict."""
        return {"weights": [np.array(w) for w in self.weights], "biases": [np.array(b) for b in self.biases],
                "activation": self.activation, "log_std": np.array(self.log_std),
                "action_low": np.array(self.action_low), "action_high": np.array(self.action_high)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, object]) -> PolicySnapshot:
        return cls([np.array(w) for w in arrays["weights"]], [np.array(b) for b in arrays["biases"]],
                   str(arrays["activation"]), np.array(arrays["log_std"]), np.array(arrays["action_low"]),
                   np.array(arrays["action_high"]))
