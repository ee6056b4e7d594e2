"""A worker that cannot reach its teacher says why (cpdrl.connecting): nothing listening, or a TLS handshake
its side refuses ("TLS: certificate not trusted"), every 30 s while it waits, and with --connect-timeout it
gives up with that finding. On 127.0.0.1 with certificates from deploy/make_certs.sh."""
from __future__ import annotations

import json
import socket
import subprocess
import time

import pytest

import cpdrl.connecting as connecting
from cpdrl.connecting import ConnectTimeout, diagnose, open_waiting
from protocol.zenoh_config import build_config
from tests.integration.test_security import fill, make_certs
from tests.service_helpers import cpdrl_command, free_endpoint, stop, tiny_job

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
