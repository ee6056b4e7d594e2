"""Zenoh key expressions of the service: `cpdrl/<namespace>/<run_id>/<channel>`, and each teacher's
`cpdrl/<namespace>/lease/<teacher_id>` key where pulling workers ask it for work.

Names that go into keys are restricted to [A-Za-z0-9_.-] (at most 64 characters), so that no name can
carry a Zenoh wildcard (`*`, `**`, `$*`), a separator, or path tricks into a key or a run directory.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from protocol.codec import ProtocolError

ROOT = "cpdrl"
DEFAULT_NAMESPACE = "default"
DEFAULT_TEACHER = "t0"  # a job's teachers are t0 ... t<N-1> (`cpdrl teacher --teachers N --teacher-index K`)
MAX_NAME_LEN = 64
_NAME = re.compile(r"[A-Za-z0-9_.\-]{1,64}")
_RESERVED = {".", ".."}


def check_name(value: object, what: str) -> str:
    """`value` if it is a safe name, else ProtocolError(what, ..., "bad_name")."""
    if not isinstance(value, str):
        raise ProtocolError(what, f"expected a string, got {type(value).__name__}", "bad_name")
    if not _NAME.fullmatch(value) or value in _RESERVED:
        shown = value if len(value) <= 80 else value[:80] + "..."
        raise ProtocolError(
            what, f"{shown!r} is not a name: use 1-{MAX_NAME_LEN} characters of [A-Za-z0-9_.-]", "bad_name"
        )
    return value


_TEACHER = re.compile(r"t[0-9]{1,6}")


def teacher_id(index: int) -> str:
    return f"t{int(index)}"


def check_teacher_id(value: object) -> str:
    """`value` if it is a teacher id (`t<k>`), else ProtocolError("teacher_id", ..., "bad_name")."""
    if not isinstance(value, str) or not _TEACHER.fullmatch(value):
        raise ProtocolError("teacher_id", f"{str(value)[:80]!r} is not a teacher id like 't0'", "bad_name")
    return value


@dataclass(frozen=True)
class RunKeys:
    """Every key of one run. `hello` is a queryable: Hello goes as a query payload, Welcome as the reply."""

    namespace: str
    run_id: str

    def __post_init__(self) -> None:
        check_name(self.namespace, "namespace")
        check_name(self.run_id, "run_id")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.namespace}/{self.run_id}"

    @property
    def hello(self) -> str:
        return f"{self.prefix}/hello"

    def contexts(self, worker_id: str) -> str:
        return f"{self.prefix}/contexts/{check_name(worker_id, 'worker_id')}"

    @property
    def episodes(self) -> str:
        return f"{self.prefix}/episodes"

    def acks(self, worker_id: str) -> str:
        return f"{self.prefix}/acks/{check_name(worker_id, 'worker_id')}"

    @property
    def eval(self) -> str:
        return f"{self.prefix}/eval"

    @property
    def status(self) -> str:
        return f"{self.prefix}/status"

    @property
    def checkpoint_put(self) -> str:
        """A queryable of the teacher: a worker sends its learner checkpoint here, a piece per query."""
        return f"{self.prefix}/checkpoint/put"

    @property
    def checkpoint_get(self) -> str:
        """A queryable of the teacher: a worker that joins asks here for the run's learner checkpoint."""
        return f"{self.prefix}/checkpoint/get"

    @property
    def alive_teacher(self) -> str:
        return f"{self.prefix}/alive/teacher"

    def alive_worker(self, worker_id: str, life: str) -> str:
        """A worker process's liveliness token, one key per life (its Hello's `life`): Zenoh reports a key's
        tokens as one, gone only when the last is, so a token another peer holds on a worker's key, or
        one an earlier life left, must never be on the key the teacher watches."""
        return f"{self.prefix}/alive/worker/{check_name(worker_id, 'worker_id')}/{check_name(life, 'life')}"

    @property
    def alive_workers(self) -> str:
        """Wildcard over the liveliness tokens of this run's workers."""
        return f"{self.prefix}/alive/worker/*/*"


@dataclass(frozen=True)
class NamespaceKeys:
    """Wildcards over all runs of a namespace, for a teacher that serves whichever runs appear."""

    namespace: str

    def __post_init__(self) -> None:
        check_name(self.namespace, "namespace")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.namespace}"

    @property
    def all(self) -> str:
        return f"{self.prefix}/**"

    @property
    def hello(self) -> str:
        return f"{self.prefix}/*/hello"

    @property
    def episodes(self) -> str:
        return f"{self.prefix}/*/episodes"

    @property
    def eval(self) -> str:
        return f"{self.prefix}/*/eval"

    @property
    def status(self) -> str:
        return f"{self.prefix}/*/status"

    @property
    def alive_workers(self) -> str:
        return f"{self.prefix}/*/alive/worker/*/*"

    @property
    def checkpoint_put(self) -> str:
        return f"{self.prefix}/*/checkpoint/put"

    @property
    def checkpoint_get(self) -> str:
        return f"{self.prefix}/*/checkpoint/get"

    def lease(self, teacher_id: str = DEFAULT_TEACHER) -> str:
        """A teacher's lease key: its queryable, where a pulling worker asks it for the next waiting run
        of the runs it owns, and its liveliness token, by which pullers find the job's teachers. A
        teacher id is `t<k>`, never a channel name, so no run key or run wildcard meets it."""
        return f"{self.prefix}/lease/{check_teacher_id(teacher_id)}"

    @property
    def leases(self) -> str:
        """Wildcard over the teachers' lease keys (a liveliness query on it lists the job's teachers)."""
        return f"{self.prefix}/lease/*"


@dataclass(frozen=True)
class ParsedKey:
    namespace: str
    run_id: str
    channel: str  # hello, contexts, episodes, acks, eval, status, alive/teacher, alive/worker, checkpoint/put|get
    worker_id: str | None = None
    life: str | None = None  # alive/worker only: the worker process's life


# The names after each channel: none, the worker id, or the worker id and its life.
_CHANNELS = {"hello": 0, "episodes": 0, "eval": 0, "status": 0, "contexts": 1, "acks": 1,
             "alive/teacher": 0, "alive/worker": 2, "checkpoint/put": 0, "checkpoint/get": 0}


def parse_key(key: str) -> ParsedKey:
    """Split a concrete key (as a sample carries it) back into names; ProtocolError("key", ...) if foreign."""
    parts = str(key).split("/")
    if len(parts) < 4 or parts[0] != ROOT:
        raise ProtocolError("key", f"{str(key)[:120]!r} is not a {ROOT}/<namespace>/<run_id>/<channel> key",
                            "bad_key")
    namespace, run_id, rest = check_name(parts[1], "key.namespace"), check_name(parts[2], "key.run_id"), parts[3:]
    for length in (2, 1):
        channel = "/".join(rest[:length])
        if channel in _CHANNELS and len(rest) == length + _CHANNELS[channel]:
            worker_id = check_name(rest[length], "key.worker_id") if _CHANNELS[channel] else None
            life = check_name(rest[length + 1], "key.life") if _CHANNELS[channel] == 2 else None
            return ParsedKey(namespace, run_id, channel, worker_id, life)
    raise ProtocolError("key", f"unknown channel in {str(key)[:120]!r}", "bad_key")
