"""The SB3 learner's policy as a protocol.policy.PolicySnapshot, for curricula that need it (VDS).

Only a diagonal-Gaussian MLP exports (PPO's MlpPolicy on a Box action space, shared trunk or not):
its Linear layers with one activation between them, the action head, and the state-independent log_std.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.distributions import DiagGaussianDistribution
from torch import nn

from protocol.policy import PolicySnapshot

ACTIVATION_NAMES: dict[type[nn.Module], str] = {nn.Tanh: "tanh", nn.ReLU: "relu"}


def gaussian_policy(model: BaseAlgorithm) -> PolicySnapshot:
    """The learner's stochastic policy, a' = clip(mean(o) + exp(log_std) z), as plain float32 arrays."""
    policy = model.policy
    if not isinstance(getattr(policy, "action_dist", None), DiagGaussianDistribution) or policy.squash_output:
        raise ValueError(f"{type(model).__name__}'s policy is not an unsquashed diagonal Gaussian: it cannot be "
                         "sent as a PolicySnapshot")
    extractor = getattr(policy, "pi_features_extractor", policy.features_extractor)
    modules = [m for part in (extractor, policy.mlp_extractor.policy_net, policy.action_net) for m in part.modules()
               if not isinstance(m, (nn.Sequential, nn.Flatten)) and not list(m.children())]
    linears = modules[0::2]
    activations = {type(m) for m in modules[1::2]}
    if (not all(isinstance(m, nn.Linear) for m in linears) or len(modules) % 2 == 0
            or len(activations) > 1 or not activations <= set(ACTIVATION_NAMES)):
        raise ValueError(f"{type(model).__name__}'s policy is not Linear layers with one activation between "
                         f"them: {[type(m).__name__ for m in modules]}")
    space = model.action_space
    return PolicySnapshot(
        weights=[m.weight.detach().cpu().numpy().astype(np.float32) for m in linears],
        biases=[m.bias.detach().cpu().numpy().astype(np.float32) for m in linears],
        activation=ACTIVATION_NAMES[activations.pop()] if activations else "tanh",
        log_std=policy.log_std.detach().cpu().numpy().astype(np.float32),
        action_low=np.asarray(space.low, dtype=np.float32),
        action_high=np.asarray(space.high, dtype=np.float32),
    )


def on_change(model: Callable[[], BaseAlgorithm]) -> Callable[[], PolicySnapshot | None]:
    """A hook giving the policy once after each gradient update of the learner (its `_n_updates`
    moved, or the learner was replaced by a restored one), else None: what the contextual recorder
    attaches to each finished episode."""
    sent: list[object] = []

    def changed() -> PolicySnapshot | None:
        learner = model()
        if sent and sent[0] is learner and sent[1] == learner._n_updates:
            return None
        sent[:] = [learner, learner._n_updates]
        return gaussian_policy(learner)

    return changed
