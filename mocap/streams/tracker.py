"""Per-body bookkeeping of a pose stream: latest sample, counters, who is publishing.

Pure: no clock, no I/O; every call takes the receive time.
:class:`mocap.streams.zenoh_io.PoseSubscriber`
wraps one :class:`PoseTracker` behind a lock and feeds it from Zenoh's thread.

Rules, per body:

* A sample whose ``t_capture_s`` is not after the last accepted one of the same publisher is
  *out of order*: counted, not used (a late packet must not move the pose back in time).
* A gap in a publisher's ``seq`` counts the missing samples as *dropped*.
* Publishers are told apart by ``publisher_id``. The first one heard is the *primary*; samples
  of any other are counted as *foreign* and not used while the primary is alive (heard within
  ``publisher_window_s``). While more than one publisher is alive the body is flagged
  ``multiple_publishers`` (spoofing or a misconfigured second bridge) for the supervisor; when
  the primary falls silent the next publisher heard becomes primary (a bridge restart draws a
  new id).
* An optional ingest check (:class:`mocap.streams.ingest.PlausibilityCheck`) may reject a sample; a
  rejection is counted by reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from mocap.streams.schema import PoseMessage

# (previous accepted sample or None, candidate) -> None if accepted, else a short reason.
IngestFn = Callable[[PoseMessage | None, PoseMessage], str | None]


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


class PoseTracker:
    """Latest sample, counters and publisher set per body (pure; time is an argument)."""

    def __init__(self, *, publisher_window_s: float = 1.0, ingest: IngestFn | None = None) -> None:
        if publisher_window_s <= 0:
            raise ValueError(f"publisher_window_s {publisher_window_s!r} must be > 0")
        self._window_s = publisher_window_s
        self._ingest = ingest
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
        if pid in b.last_seq:
            gap = (msg.seq - b.last_seq[pid] - 1) % 2**32
            # A huge "gap" is a reordered (older) packet, which the time check below catches.
            if gap < 2**31:
                b.dropped += gap
        if pid in b.last_t_capture and msg.t_capture_s <= b.last_t_capture[pid]:
            b.out_of_order += 1
            return False
        b.last_seq[pid] = msg.seq
        b.last_t_capture[pid] = msg.t_capture_s
        if self._ingest is not None:
            reason = self._ingest(b.latest, msg)
            if reason is not None:
                b.rejected[reason] = b.rejected.get(reason, 0) + 1
                return False
        b.latest = msg if msg.t_receive_s is not None else msg.received(t_receive_s)
        b.accepted += 1
        return True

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
            publisher_conflicts=b.publisher_conflicts)
