"""A worker that cannot reach its teacher says why (cpdrl.connecting): nothing listening, or a TLS handshake
its side refuses ("TLS: certificate not trusted"), every 30 s while it waits, and with --connect-timeout it
gives up with that finding; Ctrl-C ends a waiting worker at once, in one line. On 127.0.0.1 with certificates
from deploy/make_certs.sh."""
from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

import cpdrl.connecting as connecting
from cpdrl.connecting import ConnectTimeout, diagnose, open_waiting
from protocol.zenoh_config import build_config
from tests.integration.test_security import fill, make_certs
from tests.service_helpers import cpdrl_command, free_endpoint, stop, teacher_process, tiny_job, wait_until

pytestmark = pytest.mark.slow


def refused_endpoint() -> str:
    return free_endpoint()  # a port just freed: nothing listens there


def test_waiting_is_said_and_a_timeout_names_what_the_endpoint_looked_like(monkeypatch):
    monkeypatch.setattr(connecting, "WAIT_LOG_S", 0.5)
    endpoint = refused_endpoint()
    said: list[str] = []
    started = time.monotonic()
    with pytest.raises(ConnectTimeout, match="nothing listens there") as error:
        open_waiting(build_config("worker", connect=[endpoint]), [endpoint], 2.0, said.append)
    assert endpoint in str(error.value) and time.monotonic() - started < 10
    assert said and all(line.startswith("waiting ") and endpoint in line and "nothing listens there" in line
                        for line in said)
    with socket.socket() as server:  # something listens, speaking no Zenoh
        server.bind(("127.0.0.1", 0))
        server.listen()
        assert diagnose(f"tcp/127.0.0.1:{server.getsockname()[1]}", build_config("worker")) == (
            "TCP connects; waiting for the Zenoh session")
    assert diagnose("udp/127.0.0.1:9", build_config("worker")).startswith("not probed")


def test_a_worker_that_does_not_trust_its_teacher_says_so_and_gives_up(tmp_path):
    good = make_certs(tmp_path / "good", "IP:127.0.0.1", "worker-1")
    rogue = make_certs(tmp_path / "rogue", "IP:127.0.0.1", "worker-1")
    endpoint = free_endpoint().replace("tcp/", "tls/")
    teacher_config = fill("teacher-tls.json5", tmp_path / "teacher.json5", CERT_DIR=str(good))
    trusting = fill("worker-tls.json5", tmp_path / "worker.json5", CERT_DIR=str(good), WORKER_CN="worker-1",
                    TEACHER_HOST="127.0.0.1")
    distrusting = tmp_path / "distrusting.json5"  # its own certificate fine, the teacher's CA not its own
    distrusting.write_text(trusting.read_text().replace(f"{good}/ca.crt", f"{rogue}/ca.crt"))
    job = tiny_job(tmp_path, methods=["sequence"])
    (tmp_path / "job.json").write_text(json.dumps(job.to_dict()))
    log = tmp_path / "teacher.log"
    teacher = subprocess.Popen(cpdrl_command("teacher", "--job-json", str(tmp_path / "job.json"), "--zenoh-config",
                                             str(teacher_config), "--listen", endpoint),
                               stdout=open(log, "w"), stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while "teacher serving" not in log.read_text():
            assert teacher.poll() is None and time.monotonic() < deadline, log.read_text()[-2000:]
            time.sleep(0.2)
        assert "TLS handshake succeeds" in diagnose(endpoint, build_config("worker", config_file=str(trusting)))
        started = time.monotonic()
        worker = subprocess.run(cpdrl_command("worker", "--run", job.runs()[0].run_id, "--namespace", job.namespace,
                                              "--connect", endpoint, "--zenoh-config", str(distrusting),
                                              "--connect-timeout", "4", "--out", str(tmp_path / "worker")),
                                capture_output=True, text=True, timeout=90)
        assert worker.returncode == 1, worker.stdout + worker.stderr
        assert f"no connection to {endpoint} within 4 s" in worker.stderr
        assert "TLS: certificate not trusted" in worker.stderr, worker.stderr
        assert time.monotonic() - started < 60
    finally:
        stop(teacher)


def ctrl_c(process: subprocess.Popen, log: Path) -> tuple[int | None, list[str]]:
    """SIGINT to the process's whole group, as a terminal's Ctrl-C sends it: the exit code (None: still
    running 15 s later, then killed) and the lines the group printed after it."""
    printed = len(log.read_text().splitlines())
    os.killpg(process.pid, signal.SIGINT)
    try:
        code = process.wait(timeout=15)
    except subprocess.TimeoutExpired:
        code = None
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    return code, log.read_text().splitlines()[printed:]


def group_process(command: list[str], log: Path) -> subprocess.Popen:
    """A command in a process group of its own (its children too), as a shell runs it in a terminal."""
    return subprocess.Popen(command, stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True)


@pytest.mark.parametrize("worker", [[], ["--run", "point_mass-currot-s1"]], ids=["pulling", "single-run"])
def test_ctrl_c_ends_a_worker_waiting_for_a_teacher_that_never_came(tmp_path, worker):
    log = tmp_path / "worker.log"
    process = group_process(cpdrl_command("worker", *worker, "--connect", refused_endpoint(), "--out",
                                          str(tmp_path / "w")), log)
    time.sleep(3)  # inside Zenoh's open, waiting
    assert process.poll() is None, log.read_text()
    code, lines = ctrl_c(process, log)
    assert code == 130 and len(lines) == 1 and "interrupted" in lines[0], (code, log.read_text())


def test_ctrl_c_ends_a_pulling_worker_whose_teacher_died_with_one_line(tmp_path):
    """The teacher is killed while the pulling worker's child trains; Ctrl-C then ends both, the child
    quietly, the puller with one line, without waiting on the dead teacher (before, it asked it for the
    lease's report and printed the timeout)."""
    job = tiny_job(tmp_path, methods=["currot"], epochs=30)
    endpoint = free_endpoint()
    episodes = Path(job.out) / job.runs()[0].run_id / "episodes.log"
    log = tmp_path / "puller.log"
    with teacher_process(job, endpoint, tmp_path) as teacher:
        puller = group_process(cpdrl_command("worker", "--connect", endpoint, "--namespace", job.namespace,
                                             "--out", str(tmp_path / "w")), log)
        wait_until(lambda: episodes.exists() and episodes.stat().st_size > 10_000, 120, "episodes applied")
        teacher.kill()
        teacher.wait()
        wait_until(lambda: "the teacher is gone" in log.read_text(), 30, "the child to notice")
    code, lines = ctrl_c(puller, log)
    assert code == 130 and len(lines) == 1 and lines[0].endswith(": interrupted; stopped"), lines
