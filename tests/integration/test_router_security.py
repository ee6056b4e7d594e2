"""The router recipe over mutual TLS with access control (deploy/zenoh/router-tls-acl.json5) in the
namespace harness: `cpdrl router` on one host, the teacher a client of it on another
(teacher-via-router-tls.json5), workers on two more (worker-tls.json5 pointed at the router). A certified
worker serves its run through the router; a certificate of the CA that the ACL does not name gets no
welcome and hears nothing; one from another CA does not connect."""
from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy import netns
from tests.integration.test_security import DEPLOY, PRESET, REPO, Teacher, fill, make_certs, snoop_keys
from tests.service_helpers import cpdrl_command, lab_or_skip, stop, tiny_job

pytestmark = pytest.mark.slow

HOSTS = ["router", "teacher", "worker1", "worker2"]
PORT = 7447


@pytest.fixture(scope="module")
def lab() -> Iterator[netns.Lab]:
    yield from lab_or_skip(HOSTS)


@pytest.fixture(scope="module")
def routed(tmp_path_factory, lab) -> Iterator[Teacher]:
    """Router and teacher up: worker-1 may serve run 1 (and worker-2 run 2), the teacher's certificate
    teacher-1 may do everything, an intruder's certificate of the same CA nothing."""
    out = tmp_path_factory.mktemp("routed")
    router_host = lab.address("router")
    subprocess.run(["bash", str(DEPLOY / "make_certs.sh"), str(out / "certs"), f"IP:{router_host}", "teacher-1",
                    "worker-1", "worker-2", "intruder"], check=True, capture_output=True, env={**os.environ,
                                                                                              "SERVER": "router"})
    certs = out / "certs"
    namespace = f"rsec{os.getpid()}"
    job = tiny_job(out, methods=["sequence"], seeds=[0, 1], namespace=namespace)
    runs = [spec.run_id for spec in job.runs()]
    router_config = fill("router-tls-acl.json5", out / "router.json5", CERT_DIR=str(certs), NAMESPACE=namespace,
                         TEACHER_CN="teacher-1", RUN_ID_1=runs[0], RUN_ID_2=runs[1], WORKER_CN_1="worker-1",
                         WORKER_CN_2="worker-2", PULLER_CN="puller", OPERATOR_CN="operator")
    teacher_config = fill("teacher-via-router-tls.json5", out / "teacher.json5", CERT_DIR=str(certs),
                          TEACHER_CN="teacher-1", ROUTER_HOST=router_host)
    endpoint = f"tls/{router_host}:{PORT}"
    router_log, teacher_log = out / "router.log", out / "teacher.log"
    router = lab.popen("router", cpdrl_command("router", "--zenoh-config", str(router_config), "--listen", endpoint),
                       cwd=REPO, stdout=open(router_log, "w"), stderr=subprocess.STDOUT)
    (out / "job.json").write_text(json.dumps(job.to_dict()))
    teacher = lab.popen("teacher", cpdrl_command("-v", "teacher", "--job-json", str(out / "job.json"), "--zenoh-config",
                                                 str(teacher_config), "--connect", endpoint, "--lease-ms", "2000"),
                        cwd=REPO, stdout=open(teacher_log, "w"), stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while "teacher serving" not in teacher_log.read_text():
            assert teacher.poll() is None and router.poll() is None and time.monotonic() < deadline, (
                teacher_log.read_text()[-2000:] + router_log.read_text()[-2000:])
            time.sleep(0.2)
        yield Teacher(lab, teacher, endpoint, namespace, runs, out)
    finally:
        stop(teacher)
        stop(router)


def worker_config(t: Teacher, certs: Path, cn: str) -> Path:
    return fill("worker-tls.json5", t.out / f"worker-{cn}-{certs.name}.json5", CERT_DIR=str(certs), WORKER_CN=cn,
                TEACHER_HOST=t.lab.address("router"))


def test_a_certified_worker_serves_its_run_through_the_router(routed):
    t = routed
    run_1 = t.runs[0]
    report = Teacher.finish(t.start("worker1", worker_config(t, t.out / "certs", "worker-1"), worker_id="w1",
                                    join=[run_1], episodes=20))
    assert report["welcomed"] == {run_1: True} and report["acked"][run_1] == 20, report
    records = [r for r in t.records(run_1) if r.worker_id == "w1"]
    assert sorted(r.seq for r in records) == list(range(20))


def test_a_strangers_certificate_is_refused_by_the_router(routed, tmp_path):
    t = routed
    run_1 = t.runs[0]
    before = len(t.records(run_1))
    rogue = make_certs(tmp_path / "rogue", f"IP:{t.lab.address('router')}", "worker-1")
    attempts = {
        "a certificate of the CA the ACL does not name": t.start(
            "worker2", worker_config(t, t.out / "certs", "intruder"), worker_id="intruder", join=[run_1],
            listen=snoop_keys(t.namespace, run_1), linger_s=2.0),
        "an authorised name from another CA": t.start("worker2", worker_config(t, rogue, "worker-1"), join=[run_1]),
    }
    stranger, other_ca = (Teacher.finish(process) for process in attempts.values())
    assert stranger["opened"] is True and stranger["welcomed"] == {run_1: False}, stranger
    assert stranger["heard"] == [], stranger
    assert other_ca["opened"] is False and other_ca["welcomed"] == {}, other_ca
    assert len(t.records(run_1)) == before
    assert PRESET in run_1
