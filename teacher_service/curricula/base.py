"""The one interface every curriculum implements, and the registry that names them (DESIGN.md rule 2)."""
from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol.episode import Episode
from protocol.presets import Preset
from teacher_service.curricula.switches import Switches


class Curriculum(ABC):
    """A distribution over contexts that learns from finished episodes.

    Pure: values in, values out, no network, files or clocks (DESIGN.md rule 1). `version` counts the
    distribution updates, so a context can be tagged with the distribution it was drawn from.
    """

    version: int = 0
    signals: tuple[str, ...] = ()
    """Learner signals it needs with every episode (PLR: its value estimates); most need none."""
    needs_policy: bool = False
    """Whether it needs the learner's policy (VDS): episodes then carry it whenever it changed."""

    @property
    def reports(self) -> int:
        """How many times its metrics were renewed (a metrics row each); CURROT: at every update."""
        return self.version

    @abstractmethod
    def sample(self, context_id: int) -> np.ndarray:
        """Draw context `context_id` (the dealer numbers them 0, 1, 2, ...), shape [d]. Up to W contexts
        are out at once: a method that must remember what it dealt (an arm, a goal, a replay) keys it by id."""

    @abstractmethod
    def update(self, context_id: int, episode: Episode) -> None:
        """Take the finished episode of context `context_id`, in the order episodes are applied; may
        trigger a distribution update."""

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


@dataclass(frozen=True)
class Registered:
    """A curriculum's entry: its switches, and its factory `module:function`, called as
    factory(preset, seed, switches) and imported only then (CP-DRL's module loads torch)."""

    switches: type[Switches]
    factory: str
    offered: bool  # False: test-only (e.g. `sequence`), never listed to users nor accepted in their jobs

    def build(self, preset: Preset, seed: int, switches: Switches) -> Curriculum:
        module, _, function = self.factory.partition(":")
        return getattr(importlib.import_module(module), function)(preset, seed, switches)


CURRICULA: dict[str, Registered] = {}


def register(name: str, switches: type[Switches], factory: str, offered: bool = True) -> None:
    if name in CURRICULA:
        raise ValueError(f"curriculum {name!r} registered twice")
    CURRICULA[name] = Registered(switches, factory, offered)


def offered_curricula() -> list[str]:
    """The curricula a user may name, sorted."""
    return sorted(name for name, entry in CURRICULA.items() if entry.offered)


def registered(name: str, offered_only: bool = False) -> Registered:
    """The registry's entry of `name`; with `offered_only`, a test-only curriculum is unknown too."""
    entry = CURRICULA.get(name)
    if entry is None or (offered_only and not entry.offered):
        raise ValueError(f"unknown curriculum {name!r}; known: {', '.join(offered_curricula())}")
    return entry


def resolve_switches(name: str, preset: Preset, options: Mapping[str, Any]) -> Switches:
    """A curriculum's named switches on a preset, checked; a refusal names `curriculum.<name>.<key>`."""
    return registered(name).switches.resolve(preset, options, f"curriculum.{name}")


def make_curriculum(name: str, preset: Preset, seed: int, **options: Any) -> Curriculum:
    """Build a registered curriculum for a preset; `options` are its named switches."""
    return registered(name).build(preset, seed, resolve_switches(name, preset, options))


def generators(seed: int) -> tuple[np.random.Generator, np.random.Generator, int]:
    """A curriculum's own RNGs from one seed: numpy for itself, numpy for metrics, a torch seed."""
    curriculum_seq, metric_seq, torch_seq = np.random.SeedSequence([seed, 0xC0DE]).spawn(3)
    torch_seed = int(torch_seq.generate_state(1, dtype=np.uint64)[0] % (2**63))
    return np.random.default_rng(curriculum_seq), np.random.default_rng(metric_seq), torch_seed
