"""Which run a pulling worker gets next: lease offers, their confirmation, expiry and end. Pure, like
RunSession: time is passed in, no Zenoh, files or clocks; TeacherService calls it from its one loop, one
message at a time, which is what makes two workers asking at once get two different runs. The rules:

- A run is *waiting* when it is not finished, not failed, has no live worker and no lease. Only a waiting
  run is offered, the first in job order whose preset the worker named.
- An offer is a lease that holds its run for `offer_s`: the window in which the worker's child confirms
  it by joining the run with the lease id (Hello.lease_id). Unconfirmed by then, it expires and the run
  is waiting again; a Hello with an expired or ended lease is refused (`lease_expired`).
- A worker that asks again while it holds an unconfirmed offer gets that same offer back (the reply to
  its first request may have been lost), never a second run.
- Confirmed, a lease holds its run while the confirming worker is live, and for `grace_s` after that
  worker's token goes, for the pulling worker to report how its child ended: `finished` (the run is done:
  never offered again) or `released` (waiting again). Unreported by then, the lease is lost (released).
- A run released `max_releases` times is given up: the service stops it (its workers keep failing).
- A Hello without a lease (a worker started for its run, `cpdrl worker --run`) joins as before when the
  run has no lease, and is refused `busy` while it has one. A lease id of an earlier teacher (one
  restarted since, so not this teacher's nonce) is adopted when its run has no lease: a child that was
  training when the teacher restarted rejoins and goes on.
- The job is done when every run is finished or failed.
"""
from __future__ import annotations

import itertools
import secrets
from collections import Counter, defaultdict
from collections.abc import Collection, Mapping
from dataclasses import dataclass

from protocol.messages import LeaseOffer, LeaseRequest

OFFER_S = 120.0  # a child imports torch and SB3 before its Hello: seconds, tens on a busy host (as its join timeout)
GRACE_S = 30.0  # the pulling worker reports within milliseconds of its child's exit
MAX_RELEASES = 20  # as the local launcher's MAX_RESTARTS
FINISHED_FILE = "finished.json"  # in a run directory: the teacher's record that a leased run finished


@dataclass
class Lease:
    lease_id: str
    run_id: str
    holder: str  # the pulling worker it was offered to ("" for an adopted lease of an earlier teacher)
    expires_at: float | None  # None: held by a live worker
    worker: str = ""  # the worker that confirmed it by joining; "" while it is only offered

    @property
    def confirmed(self) -> bool:
        return self.worker != ""


@dataclass(frozen=True)
class Finished:
    """A leased run reported finished: what the service writes to its FINISHED_FILE."""

    run_id: str
    lease_id: str
    holder: str
    worker: str
    wall_time_s: float  # from the run's first confirmed lease to the report, earlier teachers' time included
    launches: int  # the teachers that timed it, this one included


class Leases:
    def __init__(
        self, runs: Mapping[str, str], offer_s: float = OFFER_S, grace_s: float = GRACE_S,
        max_releases: int = MAX_RELEASES, nonce: str | None = None,
        earlier: Mapping[str, tuple[float, int]] | None = None,
    ) -> None:
        """`runs`: run id -> preset, in job order (the order runs are offered in). `earlier`: run id ->
        (seconds, teachers) that earlier teachers timed it (a resumed job's `wall_clock.saved_wall`)."""
        self.presets = dict(runs)
        self.offer_s, self.grace_s, self.max_releases = offer_s, grace_s, max_releases
        self.nonce = nonce or secrets.token_hex(4)  # this teacher's lease ids: <nonce>-<n>
        self._numbers = itertools.count()
        self.by_run: dict[str, Lease] = {}
        self.ended: dict[str, str] = {}  # this teacher's lease ids that expired or ended -> their run
        self.finished: set[str] = set()
        self.releases: Counter[str] = Counter()
        self.first_confirmed: dict[str, float] = {}  # by run: when this teacher started timing it
        self.earlier = dict(earlier or {})
        self.counts: defaultdict[str, Counter[str]] = defaultdict(Counter)  # per run, for its Status
        self.just_finished: list[Finished] = []  # drained by the service (`take_events`)
        self.given_up: list[str] = []

    # -- what a pulling worker asks --------------------------------------------------------------

    def request(self, request: LeaseRequest, live: Collection[str], failed: Collection[str], now: float) -> LeaseOffer:
        """The answer to a LeaseRequest: the report of the worker's previous lease first, then an offer.
        `live`: runs with a live worker; `failed`: runs stopped on the teacher."""
        self._expire(now)
        if request.ended:
            self._end(request.worker_id, request.ended_lease, request.ended, live, now)
        if self.job_done(failed):
            stopped = sum(run in failed for run in self.presets)
            return LeaseOffer.refused("job_done", f"all {len(self.presets)} runs are done: "
                                                  f"{len(self.presets) - stopped} finished, {stopped} failed")
        if not request.presets:
            return LeaseOffer.refused("nothing_waiting", "no preset asked for (a report only)")
        pending = next((lease for lease in self.by_run.values()
                        if lease.holder == request.worker_id and not lease.confirmed), None)
        if pending is not None:
            return self._offer(pending, now)
        for run_id, preset in self.presets.items():
            if preset in request.presets and self.waiting(run_id, live, failed):
                lease = Lease(f"{self.nonce}-{next(self._numbers)}", run_id, request.worker_id, now + self.offer_s)
                self.by_run[run_id] = lease
                self.counts[run_id]["leases_offered"] += 1
                return self._offer(lease, now)
        return LeaseOffer.refused("nothing_waiting", f"every run left of {', '.join(request.presets)} is leased "
                                                     "or has a live worker")

    def waiting(self, run_id: str, live: Collection[str], failed: Collection[str]) -> bool:
        return (run_id not in self.finished and run_id not in failed and run_id not in live
                and run_id not in self.by_run)

    def job_done(self, failed: Collection[str]) -> bool:
        return all(run in self.finished or run in failed for run in self.presets)

    def _offer(self, lease: Lease, now: float) -> LeaseOffer:
        window_ms = max(1, int((lease.expires_at - now) * 1000))
        return LeaseOffer("", "", lease.run_id, self.presets[lease.run_id], lease.lease_id, window_ms)

    def _end(self, holder: str, lease_id: str, how: str, live: Collection[str], now: float) -> None:
        lease = next((lease for lease in self.by_run.values() if lease.lease_id == lease_id), None)
        if lease is None:
            run_id = self.ended.get(lease_id)
            # A late report of a finished run whose lease had run out: the run is done unless it has
            # gone on under a new lease or worker meanwhile.
            if (how == "finished" and run_id is not None and run_id not in self.by_run and run_id not in live
                    and run_id not in self.finished):
                self._finish(Lease(lease_id, run_id, holder, None, "?"), now)
            return
        if lease.holder not in ("", holder):
            self.counts[lease.run_id]["lease_reports_ignored"] += 1  # another worker's lease
            return
        del self.by_run[lease.run_id]
        self.ended[lease_id] = lease.run_id
        if how == "finished" and lease.confirmed:
            self._finish(lease, now)
        else:  # released, or "finished" without ever having joined: its child did not train the run
            self._release(lease.run_id, "leases_released")

    def _finish(self, lease: Lease, now: float) -> None:
        self.finished.add(lease.run_id)
        self.counts[lease.run_id]["leases_finished"] += 1
        self.just_finished.append(Finished(lease.run_id, lease.lease_id, lease.holder, lease.worker,
                                           *self._wall_time(lease.run_id, now)))

    def wall_times(self, now: float) -> dict[str, tuple[float, int]]:
        """Run id -> (seconds, teachers) for each run this teacher times and that is not finished yet."""
        return {run_id: self._wall_time(run_id, now) for run_id in self.first_confirmed if run_id not in self.finished}

    def _wall_time(self, run_id: str, now: float) -> tuple[float, int]:
        """(seconds, teachers): earlier teachers' time and this one's since it first confirmed the run."""
        earlier_s, launches = self.earlier.get(run_id, (0.0, 0))
        return earlier_s + now - self.first_confirmed.get(run_id, now), launches + 1

    def _release(self, run_id: str, count: str) -> None:
        self.counts[run_id][count] += 1
        self.releases[run_id] += 1
        if self.releases[run_id] == self.max_releases:
            self.given_up.append(run_id)

    def _expire(self, now: float) -> None:
        for run_id, lease in list(self.by_run.items()):
            if lease.expires_at is not None and lease.expires_at <= now:
                del self.by_run[run_id]
                self.ended[lease.lease_id] = run_id
                if lease.confirmed:
                    self._release(run_id, "leases_lost")  # its worker went and nobody reported
                else:
                    self.counts[run_id]["leases_expired"] += 1

    # -- what a joining worker asks --------------------------------------------------------------

    def check_join(self, run_id: str, worker_id: str, lease_id: str, now: float) -> tuple[str, str] | None:
        """None if a Hello for `run_id` with `lease_id` ("" for none) may go on to RunSession.join, else
        (refusal, reason) for its Welcome."""
        self._expire(now)
        lease = self.by_run.get(run_id)
        if not lease_id:
            if lease is None or lease.worker == worker_id:
                return None
            return "busy", f"run {run_id} is leased to {lease.holder or 'a pulling worker'}"
        if lease is not None:
            if lease.lease_id == lease_id:
                return None
            return "lease_expired", f"lease {lease_id} is not run {run_id}'s (it is leased as {lease.lease_id})"
        if lease_id in self.ended or lease_id.startswith(f"{self.nonce}-"):
            return "lease_expired", f"lease {lease_id} of run {run_id} expired or ended: ask for a new one"
        if run_id in self.finished:
            return "lease_expired", f"run {run_id} is finished"
        return None  # a lease of an earlier teacher: adopted by `joined`

    def joined(self, run_id: str, worker_id: str, lease_id: str, now: float) -> None:
        """RunSession accepted the worker: its lease (if any) is confirmed, held while the worker is live."""
        if not lease_id:
            return
        lease = self.by_run.get(run_id)
        if lease is None:
            lease = self.by_run[run_id] = Lease(lease_id, run_id, "", None)
            self.counts[run_id]["leases_adopted"] += 1
        if not lease.confirmed:
            self.counts[run_id]["leases_confirmed"] += 1
        lease.worker, lease.expires_at = worker_id, None
        self.first_confirmed.setdefault(run_id, now)

    def worker_left(self, run_id: str, worker_id: str, now: float) -> None:
        """The run's worker's token went: its lease waits `grace_s` for the pulling worker's report."""
        lease = self.by_run.get(run_id)
        if lease is not None and lease.worker == worker_id:
            lease.expires_at = now + self.grace_s

    # -- for the service -------------------------------------------------------------------------

    def mark_finished(self, run_id: str) -> None:
        """A run a teacher before this one recorded as finished (its FINISHED_FILE)."""
        self.finished.add(run_id)

    def take_events(self) -> tuple[list[Finished], list[str]]:
        """The runs reported finished and the runs given up since the last call."""
        events = (self.just_finished, self.given_up)
        self.just_finished, self.given_up = [], []
        return events
