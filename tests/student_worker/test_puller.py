"""The pulling worker's reports to several teachers: each teacher hears how its lease ended before the
worker takes another teacher's run.

The teachers are the teacher's own lease rules (teacher_service.leases.Leases), called directly in place
of their Zenoh queryables, on a clock the test moves: each run takes longer than the lease's grace
(GRACE_S), as it does on a busy host, so a report that waits out another run comes too late. The
integration tests (tests/integration/test_teachers.py) run the same over real Zenoh sessions.
"""
from __future__ import annotations

from protocol.messages import LeaseOffer, LeaseRequest
from student_worker.puller import PullingWorker
from teacher_service.leases import GRACE_S, Leases


class FakeTeachers(PullingWorker):
    """A pulling worker whose teachers are Leases objects. `up`: the teachers that answer, in the order
    the worker asks them; `then`: what `up` becomes at the end of each run in turn (the last stays). A run
    "trained" confirms its lease, and its worker leaves GRACE_S + 1 s later."""

    def __init__(self, rules: dict[str, Leases], up: list[str], then: list[list[str]]) -> None:
        super().__init__(None, "ns", "puller", ["point_mass"], child_command=lambda offer: [], poll_s=0.0,
                         say=lambda line: None)
        self.rules, self.up, self.then, self.now = rules, up, then, 0.0
        self.offered_by: dict[str, str] = {}  # lease id -> teacher

    def teachers(self) -> list[str]:
        return list(self.up)

    def ask(self, teacher: str, request: LeaseRequest) -> LeaseOffer | None:
        if teacher not in self.up:
            return None
        offer = self.rules[teacher].request(request, live=(), failed=(), now=self.now)
        if offer.accepted:
            self.offered_by[offer.lease_id] = teacher
        return offer

    def train(self, offer: LeaseOffer) -> int:
        rules = self.rules[self.offered_by[offer.lease_id]]
        child = f"puller-{offer.run_id}"
        rules.joined(offer.run_id, child, offer.lease_id, self.now)
        self.now += GRACE_S + 1.0
        rules.worker_left(offer.run_id, child, self.now)
        if self.then:
            self.up = self.then.pop(0)
        return 0


def two_teachers() -> dict[str, Leases]:
    return {"t0": Leases({"a0": "point_mass", "a1": "point_mass"}, nonce="n0"),
            "t1": Leases({"b0": "point_mass"}, nonce="n1")}


def test_a_teacher_that_comes_up_late_waits_for_the_report_owed_to_the_first():
    """t1 is up only after the first lease (t0's) and is then asked first: t0 still hears that its run
    finished before t1's run is taken, so no run is trained twice."""
    rules = two_teachers()
    worker = FakeTeachers(rules, up=["t0"], then=[["t1", "t0"]])
    assert worker.run() == 0
    assert [run for run, _ in worker.served] == ["a0", "b0", "a1"]
    assert rules["t0"].finished == {"a0", "a1"} and rules["t1"].finished == {"b0"}
    assert rules["t0"].counts["a0"]["leases_lost"] == 0


def test_a_report_to_a_teacher_that_did_not_answer_waits_for_it_past_another_teachers_run():
    """t0 is silent for one round after its run: its report is kept while t1's run trains, and reaches
    t0 when it answers again (as a late report: the lease ran out meanwhile, the run went nowhere)."""
    rules = two_teachers()
    worker = FakeTeachers(rules, up=["t0", "t1"], then=[["t1"], ["t0", "t1"]])
    assert worker.run() == 0
    assert [run for run, _ in worker.served] == ["a0", "b0", "a1"]
    assert rules["t0"].finished == {"a0", "a1"}
