"""Several "hosts" on one machine, for multi-host tests: network namespaces joined by a private switch.

Each host is a network namespace with one interface, `eth0`, and its own address on a private subnet
(10.77.0.0/24 by default). The hosts are wired to a bridge that lives in a namespace of its own (the
"switch"), so the lab has no link to the machine's own namespace at all: no default route, no route out,
nothing a process in a host can send can leave the machine. Each lab's names carry the creating process's
pid and a counter, so parallel test runs never clash (their subnets are separate switches, so they may
even use the same addresses).

    from deploy.netns import Lab
    with Lab(["teacher", "worker1", "worker2"]) as lab:
        teacher = lab.popen("teacher", ["python", "-m", "cpdrl", "teacher",
                                        "--listen", f"tcp/{lab.address('teacher')}:7447"])
        with lab.partition("worker1", seconds=15): ...

Needs root and iproute2. `python deploy/netns.py --cleanup` removes labs left by processes that died.
"""
from __future__ import annotations

import contextlib
import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

PREFIX = "cpnh"  # every namespace this module makes starts with it: cpnh<pid>x<n>-<host>
SWITCH = "switch"
_OWNED = re.compile(rf"^{PREFIX}(\d+)x(\d+)-")
_HOST_NAME = re.compile(r"[a-z][a-z0-9]{0,14}")  # also the switch port's interface name: at most 15 characters
_counter = itertools.count()


class LabError(RuntimeError):
    """An `ip` command failed; the message carries its stderr."""


def available() -> str | None:
    """None if labs can be built here, else why not (for pytest.skip)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    return None


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and result.returncode != 0:
        raise LabError(f"ip {' '.join(args)}: {result.stderr.strip()}")
    return result


def namespaces() -> list[str]:
    return [line.split()[0] for line in ip("netns", "list").stdout.splitlines() if line.strip()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _kill_inside(netns: str) -> None:
    """SIGKILL what still runs in one of our namespaces: only this module starts processes there."""
    for pid in ip("netns", "pids", netns, check=False).stdout.split():
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)


def remove(netns: str) -> None:
    _kill_inside(netns)
    ip("netns", "del", netns, check=False)


def cleanup_stale() -> list[str]:
    """Remove labs whose creating process is gone (a test killed before its cleanup ran)."""
    stale = [n for n in namespaces() if (m := _OWNED.match(n)) and not _alive(int(m.group(1)))]
    for netns in stale:
        remove(netns)
    return stale


@dataclass(frozen=True)
class Host:
    name: str
    netns: str
    address: str


class Lab:
    """Hosts on a private switch, built on entry and removed on exit (also when the test fails)."""

    def __init__(self, hosts: Sequence[str], subnet: str = "10.77.0", first: int = 1) -> None:
        for name in hosts:
            if not _HOST_NAME.fullmatch(name) or name == SWITCH:
                raise ValueError(f"host name {name!r}: 1-15 characters of [a-z0-9], starting with a letter, "
                                 f"not {SWITCH!r}")
        if len(set(hosts)) != len(hosts):
            raise ValueError(f"host names must be unique: {list(hosts)}")
        self.tag = f"{PREFIX}{os.getpid()}x{next(_counter)}"
        self.switch = f"{self.tag}-{SWITCH}"
        self.hosts = {
            name: Host(name, f"{self.tag}-{name}", f"{subnet}.{first + i}") for i, name in enumerate(hosts)
        }
        self.prefix_len = 24
        self._built: list[str] = []

    # -- building ------------------------------------------------------------------------------

    def __enter__(self) -> Lab:
        cleanup_stale()
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _add_netns(self, netns: str) -> None:
        ip("netns", "add", netns)
        self._built.append(netns)
        ip("-n", netns, "link", "set", "lo", "up")

    def _build(self) -> None:
        self._add_netns(self.switch)
        ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        ip("-n", self.switch, "link", "set", "br0", "up")
        for host in self.hosts.values():
            self._add_netns(host.netns)
            # One veth pair, made directly in the two namespaces: the machine's own namespace is never touched.
            ip("-n", self.switch, "link", "add", host.name, "type", "veth", "peer", "name", "eth0", "netns", host.netns)
            ip("-n", self.switch, "link", "set", host.name, "master", "br0")
            ip("-n", self.switch, "link", "set", host.name, "up")
            ip("-n", host.netns, "addr", "add", f"{host.address}/{self.prefix_len}", "dev", "eth0")
            ip("-n", host.netns, "link", "set", "eth0", "up")

    def close(self) -> None:
        """Kill what runs in the hosts and delete every namespace; safe to call twice."""
        for netns in reversed(self._built):
            remove(netns)
        self._built.clear()

    # -- using ---------------------------------------------------------------------------------

    def address(self, host: str) -> str:
        return self.hosts[host].address

    def command(self, host: str, argv: Sequence[str]) -> list[str]:
        """`argv` as run inside `host` (same files and users as the machine; only the network differs)."""
        return ["ip", "netns", "exec", self.hosts[host].netns, *argv]

    def run(self, host: str, argv: Sequence[str], **kwargs: Any) -> subprocess.CompletedProcess:
        kwargs.setdefault("capture_output", True)
        kwargs.setdefault("text", True)
        return subprocess.run(self.command(host, argv), **kwargs)

    def popen(self, host: str, argv: Sequence[str], **kwargs: Any) -> subprocess.Popen:
        return subprocess.Popen(self.command(host, argv), **kwargs)

    # -- faults --------------------------------------------------------------------------------

    def cut(self, host: str) -> None:
        """Unplug `host` at the switch: its packets are dropped silently in both directions, as when a
        cable or a switch port fails (no reset reaches either end; only timeouts and leases notice)."""
        ip("-n", self.switch, "link", "set", self.hosts[host].name, "down")

    def restore(self, host: str) -> None:
        ip("-n", self.switch, "link", "set", self.hosts[host].name, "up")

    def is_cut(self, host: str) -> bool:
        line = ip("-n", self.switch, "-o", "link", "show", self.hosts[host].name).stdout
        flags = re.search(r"<([^>]*)>", line)
        return flags is None or "UP" not in flags.group(1).split(",")

    def kill(self, host: str) -> None:
        """SIGKILL every process running on `host`, as when the machine dies (cut it first, so that no
        connection reset reaches its peers either)."""
        _kill_inside(self.hosts[host].netns)

    @contextlib.contextmanager
    def partition(self, host: str, seconds: float | None = None) -> Iterator[None]:
        """`host` cut off for the block (and at least `seconds`), then plugged back in, whatever happens."""
        started = time.monotonic()
        self.cut(host)
        try:
            yield
            if seconds is not None:
                time.sleep(max(0.0, seconds - (time.monotonic() - started)))
        finally:
            self.restore(host)


def main(argv: Sequence[str]) -> int:
    """`--cleanup`: remove stale labs; `--list`: show this module's namespaces."""
    if "--cleanup" in argv:
        for netns in cleanup_stale():
            print(f"removed {netns}")
    else:
        for netns in namespaces():
            if _OWNED.match(netns):
                print(netns)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
