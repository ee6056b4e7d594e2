"""All of a student's seeds, derived from the run's one seed."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StudentSeeds:
    learner: int  # SB3's seed: policy init, action noise, and the env's reset seed
    evaluation: int  # the evaluation contexts and episodes, never the training run's RNGs

    @classmethod
    def from_run_seed(cls, seed: int) -> StudentSeeds:
        learner, evaluation = (
            int(s.generate_state(1)[0]) for s in np.random.SeedSequence([seed, 0x57D]).spawn(2)
        )
        return cls(learner, evaluation)
