"""One status for every bridge: per-body rate, age, counts and publisher id, on Zenoh.

Each bridge (NatNet, ROS 2, Vicon, replay) keeps a :class:`StatusBook` (pure; time is an
argument), notes every pose it publishes and every input it refuses, and publishes
``book.snapshot(now)`` about once a second as JSON on ``<prefix>/_bridges/<bridge>/status``
(:class:`StatusPublisher`). That key never matches the pose keys ``<prefix>/*/pose``.
``aaal mocap-status`` shows these live and forwards them to the ground link.

Fields of a body: ``rate_hz`` (poses published in the last ``window_s``), ``age_s`` (now −
capture time of the last one, on the bridge's clock), ``published``, ``occluded`` (published
with the tracking-valid bit clear), ``dropped`` (source frames lost, e.g. NatNet frame-number
gaps, while the body was known), ``rejected`` (inputs of this body refused) and
``publisher_id`` (the id its pose messages carry). Bridge-wide ``counters`` hold the refused
inputs by reason (``malformed_frame``, ``unknown_id``, ...), so a parse failure shows while
running, not only at exit.
"""

from __future__ import annotations

import json
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from mocap.streams.schema import KeyConfig

STATUS_VERSION = 1


@dataclass(frozen=True)
class BodyStatus:
    body: str
    publisher_id: int
    rate_hz: float
    age_s: float
    published: int
    occluded: int = 0
    dropped: int = 0
    rejected: int = 0


@dataclass(frozen=True)
class BridgeStatus:
    """A bridge's state at ``t_s`` (its own monotonic clock)."""

    bridge: str
    kind: str
    state: str
    t_s: float
    bodies: tuple[BodyStatus, ...] = ()
    counters: tuple[tuple[str, int], ...] = ()
    detail: str = ""
    clock: str = "local"                   # "local", or "sync" (mocap.streams.clock_sync)
    clock_offset_s: float = math.nan       # added to capture times ("sync"); NaN: none yet
    clock_uncertainty_s: float = math.nan  # bound of that offset (half its round trip)
    version: int = field(default=STATUS_VERSION)

    def counter(self, name: str) -> int:
        return dict(self.counters).get(name, 0)


@dataclass
class _Body:
    publisher_id: int = 0
    times: deque[float] = field(default_factory=deque)
    last_capture_s: float = math.nan
    published: int = 0
    occluded: int = 0
    dropped: int = 0
    rejected: int = 0


class StatusBook:
    """Counts of one bridge (pure). Thread-safe, since bridges publish from Zenoh threads."""

    def __init__(self, bridge: str, kind: str, *, window_s: float = 1.0) -> None:
        self.bridge, self.kind, self.window_s = bridge, kind, window_s
        self.state = "starting"
        self.detail = ""
        self.clock = "local"
        self._clock_offset = (math.nan, math.nan)
        self._bodies: dict[str, _Body] = {}
        self._counters: dict[str, int] = {}
        self._lock = threading.Lock()

    def set_state(self, state: str, detail: str = "") -> None:
        with self._lock:
            self.state, self.detail = state, detail

    def set_clock(self, mode: str, offset_s: float = math.nan,
                  uncertainty_s: float = math.nan) -> None:
        with self._lock:
            self.clock, self._clock_offset = mode, (offset_s, uncertainty_s)

    def published(self, body: str, publisher_id: int, t_capture_s: float, now_s: float, *,
                  occluded: bool = False) -> None:
        with self._lock:
            b = self._bodies.setdefault(body, _Body())
            b.publisher_id = publisher_id
            b.times.append(now_s)
            b.last_capture_s = t_capture_s
            b.published += 1
            b.occluded += occluded
            self._trim(b, now_s)

    def count(self, reason: str, n: int = 1, *, body: str | None = None) -> None:
        """Count ``n`` refused inputs for ``reason`` (and against ``body`` if known)."""
        with self._lock:
            self._counters[reason] = self._counters.get(reason, 0) + n
            if body is not None:
                self._bodies.setdefault(body, _Body()).rejected += n

    def dropped(self, n: int) -> None:
        """``n`` source frames were lost: counted against every body known so far."""
        with self._lock:
            self._counters["dropped_frames"] = self._counters.get("dropped_frames", 0) + n
            for b in self._bodies.values():
                b.dropped += n

    def counters(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counters)

    def _trim(self, b: _Body, now_s: float) -> None:
        while b.times and now_s - b.times[0] > self.window_s:
            b.times.popleft()

    def snapshot(self, now_s: float) -> BridgeStatus:
        with self._lock:
            bodies = []
            for name in sorted(self._bodies):
                b = self._bodies[name]
                self._trim(b, now_s)
                bodies.append(BodyStatus(
                    body=name, publisher_id=b.publisher_id,
                    rate_hz=len(b.times) / self.window_s, age_s=now_s - b.last_capture_s,
                    published=b.published, occluded=b.occluded, dropped=b.dropped,
                    rejected=b.rejected))
            return BridgeStatus(self.bridge, self.kind, self.state, now_s, tuple(bodies),
                                tuple(sorted(self._counters.items())), self.detail,
                                self.clock, *self._clock_offset)


# ------------------------------------------------------------------------------ wire form


class StatusDecodeError(ValueError):
    """A payload was not a bridge status."""


def _num(x: float) -> float | None:
    return None if math.isnan(x) else x


def _float(x: Any) -> float:
    return math.nan if x is None else float(x)


def to_dict(s: BridgeStatus) -> dict[str, Any]:
    return {"version": s.version, "bridge": s.bridge, "kind": s.kind, "state": s.state,
            "t_s": s.t_s, "detail": s.detail, "counters": dict(s.counters),
            "clock": s.clock, "clock_offset_s": _num(s.clock_offset_s),
            "clock_uncertainty_s": _num(s.clock_uncertainty_s),
            "bodies": [{"body": b.body, "publisher_id": b.publisher_id, "rate_hz": b.rate_hz,
                        "age_s": _num(b.age_s),
                        "published": b.published, "occluded": b.occluded,
                        "dropped": b.dropped, "rejected": b.rejected} for b in s.bodies]}


def encode(s: BridgeStatus) -> bytes:
    return json.dumps(to_dict(s), separators=(",", ":")).encode()


def decode(payload: bytes) -> BridgeStatus:
    """Parse :func:`encode`'s bytes; :class:`StatusDecodeError` on anything else."""
    try:
        d = json.loads(payload)
        if d["version"] != STATUS_VERSION:
            raise StatusDecodeError(f"status version {d['version']!r}, expected "
                                    f"{STATUS_VERSION}")
        bodies = tuple(BodyStatus(
            body=str(b["body"]), publisher_id=int(b["publisher_id"]),
            rate_hz=float(b["rate_hz"]),
            age_s=_float(b["age_s"]),
            published=int(b["published"]), occluded=int(b["occluded"]),
            dropped=int(b["dropped"]), rejected=int(b["rejected"])) for b in d["bodies"])
        counters = tuple(sorted((str(k), int(v)) for k, v in dict(d["counters"]).items()))
        return BridgeStatus(str(d["bridge"]), str(d["kind"]), str(d["state"]), float(d["t_s"]),
                            bodies, counters, str(d.get("detail", "")), str(d["clock"]),
                            _float(d["clock_offset_s"]), _float(d["clock_uncertainty_s"]))
    except StatusDecodeError:
        raise
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise StatusDecodeError(f"not a bridge status: {exc!r}") from None


def format_lines(s: BridgeStatus) -> list[str]:
    """Human lines: one for the bridge, one per body."""
    bad = " ".join(f"{k} {v}" for k, v in s.counters if v)
    head = f"{s.bridge} ({s.kind}) {s.state}" + (f": {s.detail}" if s.detail else "")
    if s.clock == "sync":
        head += ("   clock NOT SYNCED" if math.isnan(s.clock_offset_s) else
                 f"   clock {s.clock_offset_s * 1e3:+.3f} ms ±{s.clock_uncertainty_s * 1e3:.3f}")
    lines = [head + (f"   {bad}" if bad else "")]
    for b in s.bodies:
        age = "-" if math.isnan(b.age_s) else f"{b.age_s * 1e3:.1f} ms"
        lines.append(f"  {b.body:<16} {b.rate_hz:6.1f} Hz  age {age:>9}  published "
                     f"{b.published}  occluded {b.occluded}  dropped {b.dropped}  rejected "
                     f"{b.rejected}  pub {b.publisher_id:016x}")
    return lines


# --------------------------------------------------------------------------------- Zenoh


def status_key(keys: KeyConfig, bridge: str) -> str:
    return f"{keys.prefix}/_bridges/{bridge}/status"


def all_status_key(keys: KeyConfig) -> str:
    return f"{keys.prefix}/_bridges/*/status"


class StatusPublisher:
    """Publishes a bridge's status (reliable, not express: it is small and rare)."""

    def __init__(self, session: zenoh.Session, bridge: str, keys: KeyConfig | None = None
                 ) -> None:
        self._pub = session.declare_publisher(status_key(keys or KeyConfig(), bridge))

    def publish(self, s: BridgeStatus) -> None:
        self._pub.put(encode(s))

    def close(self) -> None:
        self._pub.undeclare()


class StatusTicker:
    """Publishes ``book``'s snapshot every ``period_s`` and hands it to ``on_status`` (the
    CLI prints it); :meth:`final` sends the last one."""

    def __init__(self, book: StatusBook, publisher: StatusPublisher, period_s: float,
                 on_status: Callable[[BridgeStatus], None] | None = None) -> None:
        self.book, self.publisher, self.period_s = book, publisher, period_s
        self._on_status = on_status
        self._next = -math.inf

    def tick(self, now_s: float) -> None:
        if now_s >= self._next:
            self._next = now_s + self.period_s
            self.final(now_s)

    def final(self, now_s: float) -> None:
        snap = self.book.snapshot(now_s)
        self.publisher.publish(snap)
        if self._on_status is not None:
            self._on_status(snap)


def print_status(s: BridgeStatus) -> None:
    """The CLI's ``on_status``: the status lines on stderr."""
    import sys
    print("\n".join(format_lines(s)), file=sys.stderr, flush=True)
