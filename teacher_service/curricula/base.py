"""The one interface every curriculum implements, and the registry that names them."""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Callable

import numpy as np

from protocol.episode import Episode
from protocol.presets import Preset


class Curriculum(ABC):
    """A distribution over contexts that learns from finished episodes.

    Pure: values in, values out, no network, files or clocks (DESIGN.md rule 1). `version` counts the
    distribution updates, so a context can be tagged with the distribution it was drawn from.
    """

    version: int = 0

    @property
    def reports(self) -> int:
        """How many times its metrics were renewed (a metrics row each); CURROT: at every update."""
        return self.version

    @abstractmethod
    def sample(self) -> np.ndarray:
        """Draw one context, shape [d]."""

    @abstractmethod
    def update(self, episode: Episode) -> None:
        """Take one finished episode, in arrival order; may trigger a distribution update."""

    @abstractmethod
    def metrics(self) -> dict[str, float]:
        """Scalar diagnostics for logs (stable names)."""

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """The whole state, RNGs included: load_state_dict of it continues as if never stopped."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def contexts_in_use(self) -> np.ndarray:
        """The contexts the W2-to-target metric compares with the target (CURROT: the particles)."""
        raise NotImplementedError


CurriculumFactory = Callable[..., Curriculum]
CURRICULA: dict[str, CurriculumFactory] = {}


def register(name: str) -> Callable[[CurriculumFactory], CurriculumFactory]:
    def decorate(factory: CurriculumFactory) -> CurriculumFactory:
        if name in CURRICULA:
            raise ValueError(f"curriculum {name!r} registered twice")
        CURRICULA[name] = factory
        return factory

    return decorate


def make_curriculum(name: str, preset: Preset, seed: int, **options: Any) -> Curriculum:
    """Build a registered curriculum for a preset; `options` are its named switches."""
    try:
        factory = CURRICULA[name]
    except KeyError:
        raise KeyError(f"unknown curriculum {name!r}; known curricula: {sorted(CURRICULA)}") from None
    return factory(preset, seed, **options)


def generators(seed: int) -> tuple[np.random.Generator, np.random.Generator, int]:
    """A curriculum's own RNGs from one seed: numpy for itself, numpy for metrics, a torch seed."""
    curriculum_seq, metric_seq, torch_seq = np.random.SeedSequence([seed, 0xC0DE]).spawn(3)
    torch_seed = int(torch_seq.generate_state(1, dtype=np.uint64)[0] % (2**63))
    return np.random.default_rng(curriculum_seq), np.random.default_rng(metric_seq), torch_seed
