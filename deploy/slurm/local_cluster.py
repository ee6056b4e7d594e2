"""A real single-node Slurm on this machine, for testing deploy/slurm/workers.sbatch under Slurm itself.

Everything lives in one directory of the caller's: a munge key and its own `munged` (its socket there, not
the system's), a `slurm.conf` naming this host as the one node with its CPUs and memory, and the state,
spool, log and pid files of `slurmctld` and `slurmd`, which run as root on ports of their own. The node
runs `task/affinity`, so a task sees only the CPUs it was given (`os.sched_getaffinity`, `nproc`), and
`KillWait` is short, so a cancelled task's processes have seconds, not Slurm's default 30, between the
SIGTERM and the SIGKILL. No accounting database: `scontrol show job` keeps a finished job for
`MinJobAge` seconds. The daemons are stopped by their pid files on exit.

    from deploy.slurm.local_cluster import LocalCluster
    with LocalCluster(tmp_path / "slurm") as cluster:
        job = cluster.sbatch(["--array=0-1", "deploy/slurm/workers.sbatch"], env={...})
        cluster.wait_for(job, lambda tasks: all(t["JobState"] == "COMPLETED" for t in tasks), 120)

Needs root and Debian's `slurm-wlm` and `munge` (`apt-get install slurm-wlm munge`; 22.05 tried).
`python deploy/slurm/local_cluster.py DIR` starts one and keeps it up until Ctrl-C or SIGTERM
(`SLURM_CONF=DIR/slurm.conf sinfo` in another shell).
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

DAEMONS = ("munged", "slurmctld", "slurmd")  # started in this order, stopped in the other
COMMANDS = (*DAEMONS, "sbatch", "scontrol", "scancel", "sinfo")
KILL_WAIT_S = 5
MIN_JOB_AGE_S = 600  # finished jobs stay in `scontrol show job` this long


class ClusterError(RuntimeError):
    """A daemon or command failed; the message carries what it said."""


def available() -> str | None:
    """None if a local cluster can be started here, else why not (for pytest.skip)."""
    if os.geteuid() != 0:
        return "a local Slurm runs its daemons as root"
    missing = [command for command in COMMANDS if shutil.which(command) is None]
    if missing:
        return f"{', '.join(missing)} not installed (apt-get install slurm-wlm munge)"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _memory_mb() -> int:
    """The machine's memory in MiB, as `free -m` gives its total."""
    with open("/proc/meminfo") as f:
        kib = next(int(line.split()[1]) for line in f if line.startswith("MemTotal:"))
    return kib // 1024


class LocalCluster:
    """munged, slurmctld and slurmd for one node, this host, started on entry and stopped on exit."""

    def __init__(self, directory: Path, cpus: int | None = None, partition: str = "test") -> None:
        self.dir = Path(directory).resolve()
        self.cpus = cpus or os.cpu_count() or 1
        self.partition = partition
        self.node = socket.gethostname().split(".")[0]
        self.conf = self.dir / "slurm.conf"
        self.env = {**os.environ, "SLURM_CONF": str(self.conf)}

    # -- starting and stopping -------------------------------------------------------------------

    def __enter__(self) -> LocalCluster:
        try:
            self._start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _start(self) -> None:
        for sub in ("state", "spool"):
            (self.dir / sub).mkdir(parents=True, exist_ok=True)
        self.dir.chmod(0o755)  # munged wants its socket's directory searchable by every user
        key = self.dir / "munge.key"
        key.write_bytes(os.urandom(1024))
        key.chmod(0o400)
        self._daemon(["munged", "--force", f"--key-file={key}", f"--socket={self.dir / 'munge.socket'}",
                      f"--pid-file={self.dir / 'munged.pid'}", f"--log-file={self.dir / 'munged.log'}",
                      f"--seed-file={self.dir / 'munged.seed'}"])
        self.conf.write_text(self._slurm_conf())
        self._daemon(["slurmctld", "-f", str(self.conf)])
        self._daemon(["slurmd", "-f", str(self.conf)])
        deadline = time.monotonic() + 60
        while (state := self.node_state()) != "idle":
            if time.monotonic() > deadline:
                raise ClusterError(f"node {self.node} is {state!r}, not idle, after 60 s:\n{self.logs()}")
            time.sleep(0.5)

    def _slurm_conf(self) -> str:
        d = self.dir
        return "\n".join([
            "ClusterName=cpdrl-local",
            f"SlurmctldHost={self.node}",
            f"SlurmctldPort={_free_port()}",
            f"SlurmdPort={_free_port()}",
            "SlurmUser=root",
            "SlurmdUser=root",
            "AuthType=auth/munge",
            f"AuthInfo=socket={d / 'munge.socket'}",
            f"StateSaveLocation={d / 'state'}",
            f"SlurmdSpoolDir={d / 'spool'}",
            *(f"{name}PidFile={d / name.lower()}.pid" for name in ("Slurmctld", "Slurmd")),
            *(f"{name}LogFile={d / name.lower()}.log" for name in ("Slurmctld", "Slurmd")),
            "ProctrackType=proctrack/linuxproc",
            "TaskPlugin=task/affinity",  # a task's processes may run on its CPUs only
            "SelectType=select/cons_tres",
            "SelectTypeParameters=CR_Core_Memory",  # --mem-per-cpu counts against RealMemory
            "SchedulerType=sched/backfill",
            f"KillWait={KILL_WAIT_S}",
            f"MinJobAge={MIN_JOB_AGE_S}",
            "MpiDefault=none",
            "ReturnToService=2",
            "JobAcctGatherType=jobacct_gather/none",
            "AccountingStorageType=accounting_storage/none",
            f"NodeName={self.node} CPUs={self.cpus} RealMemory={_memory_mb()} State=UNKNOWN",
            f"PartitionName={self.partition} Nodes=ALL Default=YES MaxTime=INFINITE State=UP",
        ]) + "\n"

    def _daemon(self, argv: list[str]) -> None:
        result = subprocess.run(argv, capture_output=True, text=True, env=self.env, timeout=60)
        if result.returncode != 0:
            raise ClusterError(f"{argv[0]} exited {result.returncode}: {result.stderr.strip()}\n{self.logs()}")

    def close(self) -> None:
        """Stop the daemons by their pid files (SIGTERM, then SIGKILL after 10 s); safe to call twice."""
        for name in reversed(DAEMONS):
            pid_file = self.dir / f"{name}.pid"
            with contextlib.suppress(FileNotFoundError, ValueError):
                pid = int(pid_file.read_text().split()[0])
                _stop(pid)
                pid_file.unlink(missing_ok=True)

    def logs(self) -> str:
        """The tail of each daemon's log, for an error message."""
        tails = []
        for name in DAEMONS:
            path = self.dir / f"{name}.log"
            if path.exists():
                tails.append(f"--- {path.name}\n" + "\n".join(path.read_text(errors="replace").splitlines()[-15:]))
        return "\n".join(tails)

    # -- using -----------------------------------------------------------------------------------

    def run(self, argv: Sequence[str], env: Mapping[str, str] | None = None, **kwargs: Any) -> str:
        """A Slurm command against this cluster; its stdout (ClusterError if it fails)."""
        result = subprocess.run(list(argv), capture_output=True, text=True, env={**self.env, **(env or {})},
                                timeout=60, **kwargs)
        if result.returncode != 0:
            raise ClusterError(f"{' '.join(argv)} exited {result.returncode}: {result.stderr.strip()}")
        return result.stdout

    def node_state(self) -> str:
        return self.run(["sinfo", "-h", "-N", "-o", "%t"]).strip()

    def sbatch(self, args: Sequence[str], env: Mapping[str, str] | None = None, cwd: Path | None = None) -> str:
        """Submit; returns the job id."""
        out = self.run(["sbatch", "--parsable", *args], env=env, cwd=cwd)
        return out.strip().split(";")[0]

    def tasks(self, job_id: str) -> list[dict[str, str]]:
        """`scontrol show job JOB` of every array task (or of the one job), each as its fields, by task id."""
        out = self.run(["scontrol", "show", "job", "-o", job_id])
        tasks = [dict(re.findall(r"(\w+)=(\S*)", line)) for line in out.splitlines() if line.strip()]
        return sorted(tasks, key=lambda task: int(task.get("ArrayTaskId", "0") or 0))

    def wait_for(self, job_id: str, done: Callable[[list[dict[str, str]]], bool], timeout: float) -> list[dict]:
        """The job's tasks once `done(tasks)` holds; ClusterError after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        while not done(tasks := self.tasks(job_id)):
            if time.monotonic() > deadline:
                raise ClusterError(f"job {job_id} after {timeout:.0f} s: "
                                   + "; ".join(f"{t.get('JobId')} {t.get('JobState')}" for t in tasks))
            time.sleep(0.5)
        return tasks


def _stop(pid: int, timeout: float = 10.0) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGTERM)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            os.kill(pid, 0)  # ProcessLookupError once it is gone
            time.sleep(0.1)
        os.kill(pid, signal.SIGKILL)


def main(argv: Sequence[str]) -> int:
    if len(argv) != 1:
        print("usage: python deploy/slurm/local_cluster.py DIR", file=sys.stderr)
        return 2
    reason = available()
    if reason:
        print(f"cannot start a local Slurm: {reason}", file=sys.stderr)
        return 1
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # kill and timeout stop the daemons too
    with LocalCluster(Path(argv[0])) as cluster:
        print(f"Slurm up: SLURM_CONF={cluster.conf} sinfo; Ctrl-C or SIGTERM stops it", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            signal.pause()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
