"""Per-body bookkeeping of a pose stream: latest sample, counters, who is publishing.

Pure: no clock, no I/O; every call takes the receive time.
:class:`mocap.streams.zenoh_io.PoseSubscriber`
wraps one :class:`PoseTracker` behind a lock and feeds it from Zenoh's thread.

Rules, per body:

* A sample whose ``t_capture_s`` is more than ``max_future_s`` ahead of its receive time is
  *future*: counted, not used. Without this bound one packet stamped far ahead would become the
  latest and every real sample after it would be refused as out of order, for good.
* A sample whose ``t_capture_s`` is not after the last accepted one of the same publisher is
  *out of order*: counted, not used (a late packet must not move the pose back in time). Only
  accepted samples move the ordering mark, so no refused sample can lock the stream out.
* A gap in a publisher's ``seq`` counts the missing samples as *dropped*.
* Publishers are told apart by ``publisher_id``. The first one heard is the *primary*; samples
  of any other are counted as *foreign* and not used while the primary is alive (heard within
  ``publisher_window_s``). While more than one publisher is alive the body is flagged
  ``multiple_publishers`` (spoofing or a misconfigured second bridge) for the supervisor; when
  the primary falls silent the next publisher heard becomes primary (a bridge restart draws a
  new id).
* An optional ingest check (:class:`mocap.streams.ingest.PlausibilityCheck`) may reject a sample; a
  rejection is counted by reason.
* :meth:`PoseTracker.suspect` names what looks like interference on a body's key: a second
  live publisher, or, within ``publisher_window_s``, at least ``suspect_min_events`` samples of
  the primary id that were out of order, from the future, went back in ``seq``, or were refused
  as a jump (step, speed, angular rate). A sender that copies the real publisher's id and stamps
  ahead of it shows as the real samples falling out of order. The supervisor holds on it.
* After a pose was lost, :meth:`PoseTracker.reacquire` forgets the last accepted sample so the
  next one starts afresh: re-acquisition is an explicit act, never a side effect of a gap.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from mocap.streams.schema import PoseMessage

# (previous accepted sample or None, candidate) -> None if accepted, else a short reason.
IngestFn = Callable[[PoseMessage | None, PoseMessage], str | None]
# Ingest reasons that mean the stream jumped (as opposed to a sample flagged bad by its source).
_JUMPS = frozenset({"step", "speed_xy", "speed_z", "angular_rate"})


@dataclass(frozen=True)
class BodyCounters:
    """Counters of one body's stream since the subscriber started."""

    received: int = 0        # well-formed samples on this body's key
    accepted: int = 0        # samples that became the latest
    dropped: int = 0         # missing sequence numbers of the primary publisher
    out_of_order: int = 0    # capture time not after the last accepted one
    foreign: int = 0         # samples from a publisher other than the primary
    rejected: int = 0        # refused by the ingest check (all reasons)
    rejected_by_reason: tuple[tuple[str, int], ...] = ()
    publisher_conflicts: int = 0  # times a second live publisher appeared
    future: int = 0          # capture time too far ahead of the receive time
    seq_regressions: int = 0  # the primary's seq went back while its time went on
    reacquired: int = 0      # explicit re-acquisitions


@dataclass(frozen=True)
class LatestSample:
    """The last accepted sample of a body and how old it is at ``now_s``."""

    msg: PoseMessage
    age_s: float              # now_s - t_capture_s: what estimators compensate
    since_receive_s: float    # now_s - t_receive_s: how long the stream has been silent
    multiple_publishers: bool


@dataclass
class _Body:
    latest: PoseMessage | None = None
    primary: int | None = None
    last_seq: dict[int, int] = field(default_factory=dict)
    last_t_capture: dict[int, float] = field(default_factory=dict)
    last_heard: dict[int, float] = field(default_factory=dict)
    conflict_active: bool = False
    received: int = 0
    accepted: int = 0
    dropped: int = 0
    out_of_order: int = 0
    foreign: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    publisher_conflicts: int = 0
    future: int = 0
    seq_regressions: int = 0
    reacquired: int = 0
    anomalies: list[tuple[float, str]] = field(default_factory=list)  # (t_receive_s, what)


class PoseTracker:
    """Latest sample, counters and publisher set per body (pure; time is an argument)."""

    def __init__(self, *, publisher_window_s: float = 1.0, ingest: IngestFn | None = None,
                 max_future_s: float = 0.05, suspect_min_events: int = 2) -> None:
        if publisher_window_s <= 0:
            raise ValueError(f"publisher_window_s {publisher_window_s!r} must be > 0")
        if not max_future_s >= 0:
            raise ValueError(f"max_future_s {max_future_s!r} must be >= 0")
        if suspect_min_events < 1:
            raise ValueError(f"suspect_min_events {suspect_min_events!r} must be >= 1")
        self._window_s = publisher_window_s
        self._ingest = ingest
        self._max_future_s = max_future_s
        self._suspect_min = suspect_min_events
        self._bodies: dict[str, _Body] = {}
        self.malformed = 0

    def note_malformed(self) -> None:
        """Count a payload that could not be decoded (or whose body does not match its key)."""
        self.malformed += 1

    def update(self, msg: PoseMessage, t_receive_s: float) -> bool:
        """Feed one decoded sample received at ``t_receive_s``; True if it became the latest."""
        b = self._bodies.setdefault(msg.body, _Body())
        b.received += 1
        pid = msg.publisher_id
        b.last_heard[pid] = t_receive_s
        alive = self._alive(b, t_receive_s)
        if b.primary is None or b.primary not in alive:
            b.primary = pid
        if len(alive) > 1:
            if not b.conflict_active:
                b.publisher_conflicts += 1
            b.conflict_active = True
        else:
            b.conflict_active = False
        if pid != b.primary:
            b.foreign += 1
            return False
        if not msg.t_capture_s - t_receive_s <= self._max_future_s:
            b.future += 1
            self._anomaly(b, t_receive_s, "future")
            return False
        if pid in b.last_t_capture and msg.t_capture_s <= b.last_t_capture[pid]:
            b.out_of_order += 1
            self._anomaly(b, t_receive_s, "out_of_order")
            return False
        gap = 0
        if pid in b.last_seq:
            gap = (msg.seq - b.last_seq[pid] - 1) % 2**32
            # A huge "gap" with the time going on is a seq going back: one publisher never does
            # that, two senders with one id do.
            if gap >= 2**31:
                b.seq_regressions += 1
                self._anomaly(b, t_receive_s, "seq_regression")
                gap = 0
        # Refused by the ingest check below is still received, not dropped: seq moves here.
        b.dropped += gap
        b.last_seq[pid] = msg.seq
        if self._ingest is not None:
            reason = self._ingest(b.latest, msg)
            if reason is not None:
                b.rejected[reason] = b.rejected.get(reason, 0) + 1
                if reason in _JUMPS:
                    self._anomaly(b, t_receive_s, "jump")
                return False
        b.last_t_capture[pid] = msg.t_capture_s
        b.latest = msg if msg.t_receive_s is not None else msg.received(t_receive_s)
        b.accepted += 1
        return True

    def _anomaly(self, b: _Body, t_s: float, what: str) -> None:
        b.anomalies.append((t_s, what))
        # Keep only the window (bounded memory whatever the sender does).
        while b.anomalies and t_s - b.anomalies[0][0] > self._window_s:
            b.anomalies.pop(0)
        del b.anomalies[:-64]

    def suspect(self, body: str, now_s: float) -> str | None:
        """What makes ``body``'s stream look interfered with at ``now_s``, or None.

        ``multiple_publishers``, or the most recent anomaly kind (``out_of_order``,
        ``future``, ``seq_regression``, ``jump``) when at least ``suspect_min_events`` of them
        fell within ``publisher_window_s``."""
        b = self._bodies.get(body)
        if b is None:
            return None
        if len(self._alive(b, now_s)) > 1:
            return "multiple_publishers"
        recent = [w for t, w in b.anomalies if now_s - t <= self._window_s]
        return recent[-1] if len(recent) >= self._suspect_min else None

    def reacquire(self, body: str) -> None:
        """Forget ``body``'s last accepted sample: the next one is checked afresh (counted)."""
        b = self._bodies.get(body)
        if b is not None and b.latest is not None:
            b.latest = None
            b.reacquired += 1

    def _alive(self, b: _Body, now_s: float) -> set[int]:
        return {p for p, t in b.last_heard.items() if now_s - t <= self._window_s}

    def bodies(self) -> tuple[str, ...]:
        return tuple(sorted(self._bodies))

    def latest(self, body: str, now_s: float) -> LatestSample | None:
        """Last accepted sample of ``body`` with its age at ``now_s``; None if none yet."""
        b = self._bodies.get(body)
        if b is None or b.latest is None:
            return None
        t_rx = b.latest.t_receive_s if b.latest.t_receive_s is not None else now_s
        return LatestSample(msg=b.latest, age_s=now_s - b.latest.t_capture_s,
                            since_receive_s=now_s - t_rx,
                            multiple_publishers=self.multiple_publishers(body, now_s))

    def multiple_publishers(self, body: str, now_s: float) -> bool:
        """True while more than one publisher has been heard on ``body`` within the window."""
        b = self._bodies.get(body)
        return b is not None and len(self._alive(b, now_s)) > 1

    def publishers(self, body: str, now_s: float) -> frozenset[int]:
        """Publisher ids heard on ``body`` within the window."""
        b = self._bodies.get(body)
        return frozenset() if b is None else frozenset(self._alive(b, now_s))

    def counters(self, body: str) -> BodyCounters:
        b = self._bodies.get(body)
        if b is None:
            return BodyCounters()
        return BodyCounters(
            received=b.received, accepted=b.accepted, dropped=b.dropped,
            out_of_order=b.out_of_order, foreign=b.foreign, rejected=sum(b.rejected.values()),
            rejected_by_reason=tuple(sorted(b.rejected.items())),
            publisher_conflicts=b.publisher_conflicts, future=b.future,
            seq_regressions=b.seq_regressions, reacquired=b.reacquired)
