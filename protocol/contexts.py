"""Context spaces: the box of task parameters a curriculum moves through."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ContextSpace:
    """An axis-aligned box of contexts, in raw units (CURROT never normalises them)."""

    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def __post_init__(self) -> None:
        if not (len(self.names) == len(self.lower) == len(self.upper)):
            raise ValueError("ContextSpace: names, lower and upper must have the same length")
        if any(lo >= hi for lo, hi in zip(self.lower, self.upper)):
            raise ValueError(f"ContextSpace: every lower bound must be below its upper bound: {self}")

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def lb(self) -> np.ndarray:
        return np.asarray(self.lower, dtype=np.float64)

    @property
    def ub(self) -> np.ndarray:
        return np.asarray(self.upper, dtype=np.float64)

    @property
    def extent(self) -> np.ndarray:
        return self.ub - self.lb

    def clip(self, contexts: np.ndarray) -> np.ndarray:
        return np.clip(contexts, self.lb, self.ub)

    def contains(self, contexts: np.ndarray) -> np.ndarray:
        """Row-wise: is each context inside the closed box?"""
        contexts = np.atleast_2d(contexts)
        return np.all((contexts >= self.lb) & (contexts <= self.ub), axis=-1)

    def uniform(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lb, self.ub, size=(n, self.dim))
