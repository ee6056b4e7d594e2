"""Chaos: processes that crash on purpose, at random but seeded moments, for the reliability bench and tests.

Off unless the environment names it, and never set by any command of cpdrl itself:

    CPDRL_CHAOS="seed=7,worker_step=2e-5,worker_reset=1e-4,teacher_episode=3.3e-4" cpdrl sweep ...

A crash is a SIGKILL of the process itself (no clean-up, no flush: as an OOM kill or a power cut of
the process would be), announced first by one line on stderr, `cpdrl chaos: <role> <name> crashes
<where>`, which the bench counts. Each process draws from its own stream, seeded by the chaos seed,
its role and name, and its life (CPDRL_CHAOS_LIFE: how many times the launcher has started it again),
so a restarted process does not crash at the very step its predecessor did. (Only `cpdrl run` and
`cpdrl sweep` count lives; a pulling worker's children draw by their lease id instead, which holds a
teacher's random nonce: each lease its own stream, but other streams in another sweep.)
"""
from __future__ import annotations

import hashlib
import os
import signal
import sys
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np

CHAOS_VARIABLE = "CPDRL_CHAOS"
LIFE_VARIABLE = "CPDRL_CHAOS_LIFE"
# Where in an applied episode's way to durability a teacher crash lands: right after it is applied in
# memory, once its log record is written but not fsynced, or once fsynced but before it is acknowledged.
TEACHER_PHASES = ("applied", "staged", "durable")


@dataclass(frozen=True)
class Chaos:
    """Crash probabilities: per env step and per reset of a worker, per applied episode of a teacher."""

    seed: int
    worker_step: float = 0.0
    worker_reset: float = 0.0
    teacher_episode: float = 0.0

    @classmethod
    def parse(cls, text: str) -> Chaos:
        """`key=value` pairs separated by commas; every field but `seed` a probability in [0, 1)."""
        known = {f.name for f in fields(cls)}
        values: dict[str, Any] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            name, sep, value = item.partition("=")
            if not sep or name not in known:
                raise ValueError(f"{CHAOS_VARIABLE}: {item!r} is not one of {sorted(known)} = value")
            try:
                values[name] = int(value) if name == "seed" else float(value)
            except ValueError:
                raise ValueError(f"{CHAOS_VARIABLE}: {name} = {value!r} is not a number") from None
            if name != "seed" and not 0.0 <= values[name] < 1.0:
                raise ValueError(f"{CHAOS_VARIABLE}: {name} = {value} is not a probability in [0, 1)")
        if "seed" not in values:
            raise ValueError(f"{CHAOS_VARIABLE}: seed is missing (chaos is seeded)")
        return cls(**values)

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] = os.environ) -> Chaos | None:
        text = environ.get(CHAOS_VARIABLE, "").strip()
        return cls.parse(text) if text else None

    def stream(self, role: str, name: str, environ: Mapping[str, str] = os.environ) -> np.random.Generator:
        life = environ.get(LIFE_VARIABLE, "0")
        digest = hashlib.sha256(f"{self.seed}/{role}/{name}/{life}".encode()).digest()
        return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def crash(role: str, name: str, where: str) -> None:
    print(f"cpdrl chaos: {role} {name} crashes {where}", file=sys.stderr, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)


class CrashingEnv(gym.Wrapper):
    """A worker's env that crashes its process with a probability per step and per reset."""

    def __init__(self, env: gym.Env, chaos: Chaos, run_id: str, lease_id: str = "") -> None:
        """`lease_id`: a pulling worker's child (its puller counts no lives) draws streams of its lease's."""
        super().__init__(env)
        self.chaos, self.run_id = chaos, run_id
        name = f"{run_id} lease {lease_id}" if lease_id else run_id
        self.step_draws = chaos.stream("worker step", name)  # two streams: each crash moment is known in advance
        self.reset_draws = chaos.stream("worker reset", name)
        self.steps = 0

    def reset(self, **kwargs: Any) -> Any:
        if self.reset_draws.random() < self.chaos.worker_reset:
            crash("worker", self.run_id, f"at a reset (step {self.steps} of this life)")
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> Any:
        self.steps += 1
        if self.step_draws.random() < self.chaos.worker_step:
            crash("worker", self.run_id, f"at step {self.steps} of this life")
        return self.env.step(action)


class TeacherFaults:
    """The teacher's fault points (TeacherService.fault_point): each applied episode arms a crash with
    probability `teacher_episode`, at one of TEACHER_PHASES drawn uniformly; the next fault point of
    that phase crashes the process."""

    def __init__(self, chaos: Chaos, teacher_id: str) -> None:
        self.chaos, self.teacher_id = chaos, teacher_id
        self.draws = chaos.stream("teacher", teacher_id)
        self.armed: str | None = None
        self.applied = 0

    def __call__(self, phase: str) -> None:
        if phase == "applied":
            self.applied += 1
            if self.armed is None and self.draws.random() < self.chaos.teacher_episode:
                self.armed = TEACHER_PHASES[int(self.draws.integers(len(TEACHER_PHASES)))]
        if phase == self.armed:
            crash("teacher", self.teacher_id, f"with an episode {phase} (episode {self.applied} of this life)")
