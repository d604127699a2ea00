"""The app's clock for a bridge on another computer: Cristian's algorithm over a Zenoh query.

Pose capture times must be on the app's monotonic clock (docs/DESIGN.md, "Time"). A bridge
on the companion computer shares ``CLOCK_MONOTONIC`` with the app and needs nothing. A bridge
on another computer (Motive's PC, the arena laptop) asks the app's :class:`ClockServer`
(a queryable on ``<prefix>/_clock``, served by the app's mocap source and by ``aaal
ev-bridge``) for its time:

    t0 = local send time,  T = the app's time in the reply,  t1 = local receive time
    offset = T − (t0 + t1) / 2,   |error| ≤ (t1 − t0) / 2

as the NatNet SDK itself syncs with Motive, and as ``aaal_flight.edges.vehicle_clock``
maps PX4's boot time: of the exchanges in a sliding window, the one with the smallest round
trip bounds the error best, and its offset is used. :class:`OffsetFilter` is that rule, pure
(times are arguments); :class:`ClockSync` runs the exchanges on its own thread.

A bridge in ``[clock] mode = "sync"`` adds the offset to every capture time, and publishes
nothing while no exchange within ``max_uncertainty_s`` is in the window (counted
``clock_unsynced``): a pose on the wrong clock is worse than none. Two servers answering one
query (two apps on different computers) are refused alike: one bridge can re-base onto one
app's clock only. Its status carries the offset and its bound; ``aaal mocap-status`` shows
them.
"""

from __future__ import annotations

import hashlib
import math
import secrets
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import zenoh

from mocap.base.tomlconf import positive
from mocap.streams.schema import KeyConfig

_REPLY = struct.Struct("<d")
_NONCE_BYTES = 8
_ID_BYTES = 8


def clock_key(keys: KeyConfig) -> str:
    return f"{keys.prefix}/_clock"


@dataclass(frozen=True)
class ClockConfig:
    """``[clock]`` of a bridge: ``local`` (same computer as the app) or ``sync`` (another)."""

    mode: Literal["local", "sync"] = "local"
    period_s: float = field(default=0.5, metadata=positive())
    window_s: float = field(default=30.0, metadata=positive())
    max_uncertainty_s: float = field(default=0.002, metadata=positive())
    timeout_s: float = field(default=1.0, metadata=positive())


def _monotonic_clock_id() -> bytes:
    """This boot's id (Linux), which names its CLOCK_MONOTONIC; random where there is none."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_bytes().strip()
    except OSError:
        return _PROCESS_ID
    return hashlib.sha256(b"aaal-clock:" + boot).digest()[:_ID_BYTES]


_PROCESS_ID = secrets.token_bytes(_ID_BYTES)


class ClockServer:
    """Answers every clock query with ``clock()`` (the app's clock), the query's nonce and
    this server's random id (so a bridge sees two servers answering, and refuses both)."""

    def __init__(self, session: zenoh.Session, keys: KeyConfig | None = None, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        # The id names the clock, not the process: every server on one machine reading its
        # CLOCK_MONOTONIC (the app, the EV bridge) answers alike, so they never conflict.
        self.server_id = _monotonic_clock_id() if clock is time.monotonic else \
            secrets.token_bytes(_ID_BYTES)
        self.key = clock_key(keys or KeyConfig())
        self.answered = 0
        self._q = session.declare_queryable(self.key, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        nonce = query.payload.to_bytes() if query.payload is not None else b""
        if len(nonce) != _NONCE_BYTES:
            return  # not one of ours: no answer
        query.reply(query.key_expr, _REPLY.pack(self._clock()) + nonce + self.server_id)
        self.answered += 1

    def close(self) -> None:
        self._q.undeclare()


@dataclass(frozen=True)
class OffsetEstimate:
    offset_s: float          # add to a local time to get the app's time
    uncertainty_s: float     # half the round trip of the exchange it comes from
    t_local_s: float         # when that exchange ended


class OffsetFilter:
    """Best (smallest round-trip) exchange of a sliding window (pure)."""

    def __init__(self, window_s: float = 30.0) -> None:
        self.window_s = window_s
        self._samples: deque[OffsetEstimate] = deque()
        self.exchanges = 0

    def add(self, t0_s: float, t_server_s: float, t1_s: float) -> OffsetEstimate | None:
        """One exchange; None (refused) when the times are not finite or go backwards."""
        if not all(math.isfinite(v) for v in (t0_s, t_server_s, t1_s)) or t1_s < t0_s:
            return None
        est = OffsetEstimate(t_server_s - 0.5 * (t0_s + t1_s), 0.5 * (t1_s - t0_s), t1_s)
        self._samples.append(est)
        self.exchanges += 1
        return est

    def best(self, now_s: float) -> OffsetEstimate | None:
        while self._samples and now_s - self._samples[0].t_local_s > self.window_s:
            self._samples.popleft()
        return min(self._samples, key=lambda e: e.uncertainty_s, default=None)


class ClockSync:
    """Queries the app's clock every ``period_s`` on a thread; :meth:`offset` is thread-safe."""

    def __init__(self, session: zenoh.Session, cfg: ClockConfig,
                 keys: KeyConfig | None = None, *, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.cfg, self._session, self._clock = cfg, session, clock
        self.key = clock_key(keys or KeyConfig())
        self._filter = OffsetFilter(cfg.window_s)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.bad_replies = 0
        self.conflicts = 0       # exchanges answered by more than one server (none used)
        self.server_changes = 0  # a new server id (the app restarted): the window restarts
        self._server_id: bytes | None = None
        self._thread = threading.Thread(target=self._run, name="clock-sync", daemon=True)
        self._thread.start()

    def exchange(self) -> None:
        nonce = secrets.token_bytes(_NONCE_BYTES)
        t0 = self._clock()
        got: list[tuple[float, float, bytes]] = []  # (server time, t1, server id)
        # No consolidation: Zenoh's default keeps one reply per key, which would hide a second
        # server answering on the same key.
        for reply in self._session.get(self.key, payload=nonce, timeout=self.cfg.timeout_s,
                                       consolidation=zenoh.ConsolidationMode.NONE):
            t1 = self._clock()
            ok = reply.ok
            data = ok.payload.to_bytes() if ok is not None else b""
            if len(data) != _REPLY.size + _NONCE_BYTES + _ID_BYTES or \
                    data[_REPLY.size:_REPLY.size + _NONCE_BYTES] != nonce:
                with self._lock:
                    self.bad_replies += 1
                continue
            got.append((_REPLY.unpack_from(data)[0], t1, data[-_ID_BYTES:]))
        with self._lock:
            ids = {g[2] for g in got}
            if len(ids) > 1:  # two clocks answer: which is the app's is unknowable, use none
                self.conflicts += 1
                self._filter = OffsetFilter(self.cfg.window_s)
                return
            for t_server, t1, sid in got:
                if sid != self._server_id:
                    if self._server_id is not None:
                        self.server_changes += 1
                    self._server_id = sid
                    self._filter = OffsetFilter(self.cfg.window_s)
                if self._filter.add(t0, t_server, t1) is None:
                    self.bad_replies += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.exchange()
            except Exception:  # noqa: BLE001 - a session closing under us ends the thread
                if self._stop.is_set():
                    return
                with self._lock:
                    self.bad_replies += 1
            self._stop.wait(self.cfg.period_s)

    def estimate(self) -> OffsetEstimate | None:
        with self._lock:
            return self._filter.best(self._clock())

    def offset(self) -> float | None:
        """The offset to add to local times, or None while none is good enough."""
        est = self.estimate()
        if est is None or est.uncertainty_s > self.cfg.max_uncertainty_s:
            return None
        return est.offset_s

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=self.cfg.timeout_s + 1.0)


def offset_source(sync: ClockSync | None, book: object | None = None
                  ) -> Callable[[], float | None]:
    """What a bridge calls per sample: 0.0 without sync, else the offset or None (unsynced).

    With a :class:`mocap.bridges.status.StatusBook` as ``book`` the estimate is noted in it.
    """
    if sync is None:
        return lambda: 0.0

    def offset() -> float | None:
        est = sync.estimate()
        if book is not None:
            set_clock = book.set_clock  # type: ignore[attr-defined]
            if est is None:
                set_clock("sync")
            else:
                set_clock("sync", est.offset_s, est.uncertainty_s)
        return sync.offset()

    return offset
