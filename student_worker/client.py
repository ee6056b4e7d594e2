"""A client for any learner: a gymnasium wrapper whose resets take the run's contexts from the teacher.

    env = TeacherContexts(gym.make("cpdrl/PointMass-v0"), run_id="point_mass-cp_drl-s1",
                          connect="tcp/127.0.0.1:7447")
    obs, info = env.reset()          # the next context the teacher dealt
    ...                              # any training loop; each finished episode is reported
    env.evaluate(act, epoch, env.total_steps)   # the run's evaluations.csv row of this epoch
    env.save_learner(epoch, data)    # optional: the learner's checkpoint, kept by the teacher, so that
    env.load_learner()               #   the run can go on from it on another host
    env.finish(); env.close()        # wait for the last acknowledgements

The guarantees are the SB3 worker's (it uses this wrapper): contexts come under the credit window,
episodes are sent at least once (spooled to disk until acknowledged, sent again after a restart) and
applied once by the teacher. One wrapper per run: a run has one stream of episodes, so a vectorised env
of N wrapped copies is refused (N resets would want N contexts at once, more than the credit window
deals), and so is a wrapper used in a process forked from the one that opened its Zenoh session (a
forked Zenoh session hangs: use a DummyVecEnv, or spawn and create the wrapper in the child).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import zenoh

from protocol.episode import Episode
from protocol.keys import DEFAULT_NAMESPACE
from protocol.presets import PRESETS, Preset
from protocol.runspec import RunSpec
from protocol.zenoh_config import DEFAULT_ENDPOINT, build_config, open_session
from student_worker.connection import TeacherConnection
from student_worker.contextual import ContextualRecorder, PolicyHook, SignalHook
from student_worker.evaluation import Actor, EvaluationResult, evaluate_protocol

_CONNECTED: set[tuple[str, str]] = set()  # (namespace, run_id) of this process's own wrappers


def preset_of(env: gym.Env) -> str:
    """The one preset whose environment `env` is; ambiguous or unknown ones must be named."""
    env_id = env.spec.id if env.spec is not None else None
    names = [p.name for p in PRESETS.values() if p.env_id == env_id]
    if len(names) != 1:
        raise ValueError(
            f"cannot tell the preset of env {env_id!r} (candidates: {names or sorted(PRESETS)}): pass preset=..."
        )
    return names[0]


class TeacherContexts(ContextualRecorder):
    def __init__(
        self, env: gym.Env, run_id: str | None = None, connect: str | list[str] = DEFAULT_ENDPOINT, *,
        namespace: str = DEFAULT_NAMESPACE, preset: str | None = None, signals: SignalHook | None = None,
        policy: PolicyHook | None = None,
        out: str | Path = "runs/client", worker_id: str | None = None, zenoh_config: str | None = None,
        join_timeout_s: float = 120.0, connection: TeacherConnection | None = None,
    ) -> None:
        """Join run `run_id` on the teacher at `connect` (or use a joined `connection`, as the SB3 worker
        does). Episodes wait for their acknowledgement in `out`/<run_id>/student/. `signals` and `policy`
        are used only when the run's curriculum asks for them (Welcome.signals, Welcome.policy); a run
        that asks refuses to deal a context until they are given (or set later as .signals, .policy_hook)."""
        self._owned: zenoh.Session | None = None
        if connection is None:
            connection = self._connect(env, run_id, connect, namespace, preset, out, worker_id, zenoh_config,
                                       join_timeout_s)
        if connection.wrapped:
            raise ValueError(
                f"run {connection.keys.run_id} already has a TeacherContexts: one wrapped env per run (a run has "
                "one stream of episodes; wrap one env and use a DummyVecEnv of it)"
            )
        connection.wrapped = True
        self.connection = connection
        self.run_spec: RunSpec = connection.spec
        self.preset: Preset = self.run_spec.resolved_preset()
        self.total_steps = 0  # env steps taken through this wrapper
        self._pid = os.getpid()
        super().__init__(env, self._next_context, self._report, self.preset.gamma)
        if signals is not None:
            self.signals = self._requested(signals)
        if policy is not None and connection.session.needs_policy:
            self.policy_hook = policy

    def _connect(
        self, env: gym.Env, run_id: str | None, connect: str | list[str], namespace: str, preset: str | None,
        out: str | Path, worker_id: str | None, zenoh_config: str | None, join_timeout_s: float,
    ) -> TeacherConnection:
        """A Zenoh session of this wrapper's own and a joined connection to the run, the spool sent."""
        if run_id is None:
            raise ValueError("TeacherContexts needs run_id= (e.g. 'point_mass-cp_drl-s1') or connection=")
        if (namespace, run_id) in _CONNECTED:
            raise ValueError(f"run {run_id} already has a TeacherContexts in this process: one wrapped env per run")
        preset_name = preset or preset_of(env)
        endpoints = [connect] if isinstance(connect, str) else list(connect)
        self._owned = open_session(build_config("worker", connect=endpoints, config_file=zenoh_config))
        try:
            connection = TeacherConnection(
                self._owned, namespace, run_id, preset_name, Path(out) / run_id / "student",
                worker_id=worker_id, join_timeout_s=join_timeout_s,
            )
            connection.join()
            connection.restore_spool()
        except BaseException:
            self._owned.close()
            raise
        _CONNECTED.add((namespace, run_id))
        return connection

    def _next_context(self) -> np.ndarray:
        if os.getpid() != self._pid:
            raise RuntimeError(
                "TeacherContexts used in a forked process: a Zenoh session does not survive fork. Create "
                "the wrapped env in the process that steps it (a DummyVecEnv, or a spawned worker)."
            )
        session = self.connection.session
        if session.signals and self.signals is None:
            raise ValueError(f"run {session.run_id}'s curriculum needs the learner signals {list(session.signals)} "
                             "with every episode: give TeacherContexts signals=(episode, observations) -> {name: "
                             "per-step values}")
        if session.needs_policy and self.policy_hook is None:
            raise ValueError(f"run {session.run_id}'s curriculum needs the learner's policy: give TeacherContexts "
                             "policy=() -> protocol.policy.PolicySnapshot when it changed since the last call, "
                             "else None")
        return self.connection.next_context()

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        self.total_steps += 1
        return super().step(action)

    def _requested(self, signals: SignalHook) -> SignalHook:
        """The hook's signals that the run's curriculum asks for (Welcome.signals), the others left out."""
        wanted = self.connection.session.signals
        return lambda episode, observations: {
            name: values for name, values in signals(episode, observations).items() if name in wanted
        }

    def _report(self, context: np.ndarray, episode: Episode) -> None:
        self.connection.report_episode(episode)

    def evaluate(self, act: Actor, epoch: int, env_steps: int | None = None) -> EvaluationResult:
        """Score `act` by the run's evaluation protocol (its preset's contexts and seeds for this epoch)
        and report it: a row of the run's evaluations.csv. Evaluation envs are fresh, unwrapped ones."""
        result = evaluate_protocol(act, self.preset, self.run_spec.seed, epoch)
        self.report_evaluation(epoch, self.total_steps if env_steps is None else env_steps, result)
        return result

    def report_evaluation(self, epoch: int, env_steps: int, result: EvaluationResult) -> None:
        self.connection.report_evaluation(epoch, env_steps, result)

    def save_learner(self, epoch: int, data: bytes) -> bool:
        """Keep `data`, this learner's checkpoint after `epoch` epochs in any format of the learner's own,
        at the teacher (pieces, digest-checked, durable before the last ack): a worker on another host
        then resumes the run from it with `load_learner`. True once stored. The teacher never reads it;
        the loader must (load parameters only, never unpickle what came over the network)."""
        return self.connection.send_checkpoint(epoch, data)

    def load_learner(self, newer_than: int = -1) -> tuple[int, bytes] | None:
        """The run's learner checkpoint at the teacher, if one of a later epoch than `newer_than` is
        stored: (its epoch, its bytes); else None."""
        fetched = self.connection.fetch_checkpoint(newer_than)
        return None if fetched is None else (fetched[0], fetched[2])

    def finish(self, ack_timeout_s: float = 60.0) -> None:
        """Wait until the teacher has acknowledged every episode and evaluation sent."""
        self.connection.finish(ack_timeout_s)

    def close(self) -> None:
        super().close()
        if self._owned is not None:  # the connection is this wrapper's own
            self.connection.close()
            self._owned.close()
            self._owned = None
            _CONNECTED.discard((self.connection.keys.namespace, self.connection.keys.run_id))
