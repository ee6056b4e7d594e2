"""A learner-less scripted student for delivery tests and load generation: it may serve several runs.

For each context it is dealt it answers at once with a synthetic one-step episode on that context, so a
test can check every context came back exactly once, to its own run.
"""
from __future__ import annotations

import queue
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from protocol.codec import ProtocolError
from protocol.episode import Episode
from protocol.keys import RunKeys
from protocol.messages import from_bytes, limits_for
from protocol.presets import get_preset
from student_worker.connection import say_hello
from student_worker.session import StudentSession

BLOCK, RELIABLE = zenoh.CongestionControl.BLOCK, zenoh.Reliability.RELIABLE


def one_step_episode(context: np.ndarray, state_dim: int, action_dim: int) -> Episode:
    return synthetic_episode(context, state_dim, action_dim, length=1, rng=None)


def synthetic_episode(
    context: np.ndarray, state_dim: int, action_dim: int, length: int, rng: np.random.Generator | None
) -> Episode:
    """An episode of `length` steps: zeros, or random values when an rng is given (for payload checks)."""
    def draw(*shape: int) -> np.ndarray:
        return (rng.standard_normal(shape) if rng is not None else np.zeros(shape)).astype(np.float32)

    states = draw(length + 1, state_dim)
    rewards = draw(length) if rng is not None else np.ones(length, np.float32)
    dones = np.zeros(length, bool)
    dones[-1] = True
    total = float(rewards.astype(np.float64).sum())
    return Episode(
        context=context, states=states[:-1], actions=draw(length, action_dim), rewards=rewards,
        next_states=states[1:], dones=dones, discounted_return=total, undiscounted_return=total, success=False,
    )


class ScriptedStudent:
    """A StudentSession per run behind one Zenoh session; it answers each context at once."""

    def __init__(
        self, session: zenoh.Session, namespace: str, run_ids: list[str], preset: str, worker_id: str,
        episode_length: int = 1, seed: int | None = None,
    ) -> None:
        """Episodes of `episode_length` steps, random when `seed` is given (zeros otherwise)."""
        self.episode_length = episode_length
        self.rng = None if seed is None else np.random.default_rng(seed)
        self.zenoh = session
        self.preset = get_preset(preset)
        self.limits = limits_for(self.preset)
        self.worker_id = worker_id
        self.keys = {run_id: RunKeys(namespace, run_id) for run_id in run_ids}
        self.sessions = {run_id: StudentSession(run_id, worker_id, preset) for run_id in run_ids}
        self.sent: dict[str, list[bytes]] = {run_id: [] for run_id in run_ids}
        self.received: dict[str, list[tuple[int, np.ndarray]]] = {run_id: [] for run_id in run_ids}
        self.foreign: list[str] = []
        self.acked: dict[str, set[int]] = {run_id: set() for run_id in run_ids}
        self.inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
        self.handlers: dict[str, Callable[[str, bytes], None]] = {"ack": self._on_ack, "contexts": self._on_contexts}
        self._handles: list[Any] = []
        self.publishers = {}
        for run_id, keys in self.keys.items():
            for channel, key in (("contexts", keys.contexts(worker_id)), ("ack", keys.acks(worker_id))):
                self._handles.append(session.declare_subscriber(
                    key, lambda s, r=run_id, c=channel: self.inbox.put((r, c, s.payload.to_bytes()))
                ))
            self._handles.append(session.liveliness().declare_token(
                keys.alive_worker(worker_id, self.sessions[run_id].life)))
            self.publishers[run_id] = session.declare_publisher(keys.episodes, congestion_control=BLOCK,
                                                                reliability=RELIABLE)
        self.last_seq: dict[str, int] = {}  # per run, the seq up to which serve() answers

    def join(self, timeout_s: float = 30.0) -> None:
        for run_id, keys in self.keys.items():
            session = self.sessions[run_id]
            deadline = time.monotonic() + timeout_s
            while say_hello(self.zenoh, keys, session, self.limits)[1] is None:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"{run_id}: no welcome")
                time.sleep(0.2)

    def serve(self, episodes_per_run: int, timeout_s: float = 60.0) -> None:
        """Answer contexts until each run has had `episodes_per_run` more episodes acknowledged (numbered
        on from the Welcome's last acknowledged seq, so a worker id's new life goes on after its old one)."""
        self.last_seq = {run_id: session.seq + episodes_per_run for run_id, session in self.sessions.items()}
        wanted = {run_id: len(acked) + episodes_per_run for run_id, acked in self.acked.items()}
        deadline = time.monotonic() + timeout_s
        while any(len(acked) < wanted[run_id] for run_id, acked in self.acked.items()):
            if time.monotonic() > deadline:
                raise TimeoutError(f"acknowledged so far: { {r: len(a) for r, a in self.acked.items()} }")
            try:
                run_id, channel, payload = self.inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                self.handlers[channel](run_id, payload)
            except ProtocolError:
                continue  # counted by the session (foreign contexts) or not ours to answer

    def _on_ack(self, run_id: str, payload: bytes) -> None:
        ack = from_bytes(payload, "ack", self.limits)
        self.sessions[run_id].receive_ack(ack)
        self.acked[run_id].update(ack.seqs.tolist())

    def _on_contexts(self, run_id: str, payload: bytes) -> None:
        batch = from_bytes(payload, "contexts", self.limits)
        session = self.sessions[run_id]
        if batch.run_id != run_id:
            self.foreign.append(batch.run_id)
        session.receive_contexts(batch)
        while session.seq < self.last_seq.get(run_id, 0) and (context := session.next_context()) is not None:
            self.received[run_id].append((session.current.context_id, context.copy()))
            episode = synthetic_episode(
                context, self.preset.state_dim, self.preset.action_dim, self.episode_length, self.rng
            )
            for payload in session.episode(episode, time.monotonic()).episodes:
                self.sent[run_id].append(payload)
                self.publishers[run_id].put(payload)

    def close(self) -> None:
        for handle in self._handles:
            handle.undeclare()
