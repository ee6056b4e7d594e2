"""CP-DRL (Cho et al.): CURROT ranking contexts by R + CM, CM the weighted ensemble disagreement."""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from protocol.episode import Episode
from protocol.presets import CPDRLSettings, CurrotSettings, Preset
from teacher_service.curricula.currot import Currot
from teacher_service.curricula.switches import COMPONENTS, CPDRLSwitches
from teacher_service.ensembles import CausalEnsembles


def causal_misalignment(disagreements: dict[str, float], settings: CPDRLSettings) -> float:
    """CM = sum_i w_i * D_i (multiplicative, the paper) or sum_i w_i / D_i (divisive, the BW code), over
    the components of nonzero weight (a zero term adds exactly 0.0; a skipped component's D is nan)."""
    weighted = [c for c in COMPONENTS if settings.weights[c] != 0]
    if settings.combination == "multiplicative":
        return float(sum(settings.weights[c] * disagreements[c] for c in weighted))
    if settings.combination == "divisive":
        return float(sum(settings.weights[c] / disagreements[c] for c in weighted))
    raise ValueError(f"combination must be 'multiplicative' or 'divisive', not {settings.combination!r}")


class CPDRL(Currot):
    """CURROT fed with R + CM(c); the ensembles score each episode, then take one Adam step on it."""

    def __init__(self, preset: Preset, settings: CurrotSettings, cp_drl: CPDRLSettings, seed: int) -> None:
        super().__init__(preset, settings, seed)
        self.cp_drl = cp_drl
        generator = torch.Generator().manual_seed(self.torch_seed)
        self.ensembles = CausalEnsembles(preset.state_dim, preset.action_dim, cp_drl, generator)
        # The reference never reports one-step episodes; its off-by-one alignment could not score them.
        self.min_length = 1 if cp_drl.report_one_step_episodes and cp_drl.alignment == "paper" else 2
        self.batch_bonus: list[float] = []
        self.batch_disagreements: list[dict[str, float]] = []

    def update(self, context_id: int, episode: Episode) -> None:
        if episode.length < self.min_length:
            return
        super().update(context_id, episode)

    def performance(self, episode: Episode) -> float:
        disagreements = self.ensembles.observe(episode)
        bonus = causal_misalignment(disagreements, self.cp_drl)
        self.batch_bonus.append(bonus)
        self.batch_disagreements.append(disagreements)
        return super().performance(episode) + bonus

    def update_distribution(self, contexts: np.ndarray, returns: np.ndarray) -> None:
        if self.cp_drl.bonus_pairing != "own":
            returns = self.reassigned_bonus(returns)
        super().update_distribution(contexts, returns)
        self._metrics["cp_drl/causal_misalignment"] = float(np.mean(self.batch_bonus))
        for c in COMPONENTS:
            self._metrics[f"cp_drl/disagreement_{c}"] = float(np.mean([d[c] for d in self.batch_disagreements]))
        self.batch_bonus, self.batch_disagreements = [], []

    def reassigned_bonus(self, returns: np.ndarray) -> np.ndarray:
        """R + another bonus of the batch in place of each context's own R + CM (the controls)."""
        bonus = np.array(self.batch_bonus)
        assert bonus.shape == returns.shape, "one bonus per reported episode of the batch"
        if self.cp_drl.bonus_pairing == "shuffled":
            return returns - bonus + bonus[self.rng.permutation(bonus.size)]
        return returns - bonus + bonus.mean()

    def state_dict(self) -> dict[str, Any]:
        return {
            **super().state_dict(),
            "ensembles": self.ensembles.state_dict(),
            "batch_bonus": list(self.batch_bonus),
            "batch_disagreements": [dict(d) for d in self.batch_disagreements],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.ensembles.load_state_dict(state["ensembles"])
        self.batch_bonus = [float(b) for b in state["batch_bonus"]]
        self.batch_disagreements = [dict(d) for d in state["batch_disagreements"]]


def make_cp_drl(preset: Preset, seed: int, switches: CPDRLSwitches | None = None) -> CPDRL:
    """`switches` come checked from the registry; None (a direct call, e.g. a benchmark): the preset's."""
    if switches is None:
        switches = CPDRLSwitches.resolve(preset, {}, "curriculum.cp_drl")
    return CPDRL(preset, switches.currot_settings(), switches.cp_drl_settings(), seed)
