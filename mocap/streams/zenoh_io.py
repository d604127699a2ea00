"""Zenoh sessions, pose publishers and the pose subscriber.

Session config (:class:`ZenohConfig`, a TOML table): peer mode with multicast scouting by
default, which finds the other processes on one machine without configuration (~0.5 s); an
arena router is reached with explicit ``connect`` endpoints, and tests use explicit
``tcp/127.0.0.1:PORT`` endpoints with scouting off, which connect in milliseconds.
Authentication: user/password (``[auth]``) and TLS / mutual TLS (``[tls]``, with ``tls/``
endpoints) map onto Zenoh's own ``transport.auth.usrpwd`` and ``transport.link.tls``.

The subscriber's callback runs on a Zenoh thread: it decodes, stamps the receive time and feeds
a :class:`mocap.streams.tracker.PoseTracker` under a lock. The app reads
:meth:`PoseSubscriber.latest`
(any thread) or takes an :class:`asyncio.Queue` from :meth:`PoseSubscriber.queue`, filled
through ``loop.call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import json
import secrets
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import zenoh

from mocap.base.tomlconf import bounds
from mocap.streams.ingest import PlausibilityCheck, PlausibilityConfig
from mocap.streams.schema import KeyConfig, MocapDecodeError, PoseMessage, decode, encode
from mocap.streams.tracker import BodyCounters, IngestFn, LatestSample, PoseTracker

Clock = Callable[[], float]


@dataclass(frozen=True)
class AuthConfig:
    """Zenoh user/password authentication.

    A connecting side sets ``user`` and ``password`` (or ``password_file``, a file whose first
    line is the password, read when the session opens: secrets stay out of flight configs); a
    listening side (router or peer that accepts) sets ``dictionary_file``, a text file of
    ``user:password`` lines. All empty: off.
    """

    user: str = ""
    password: str = ""
    password_file: str = ""
    dictionary_file: str = ""

    def __post_init__(self) -> None:
        if self.password and self.password_file:
            raise ValueError("auth: give password or password_file, not both")
        if bool(self.user) != bool(self.password or self.password_file):
            raise ValueError("auth: user and password (or password_file) must be given together")

    def resolved_password(self) -> str:
        """The password, read from ``password_file`` when that is how it is given."""
        if not self.password_file:
            return self.password
        try:
            with open(self.password_file, encoding="utf-8") as fh:
                return fh.readline().strip()
        except OSError as exc:
            raise ValueError(f"auth.password_file {self.password_file!r}: {exc}") from None


@dataclass(frozen=True)
class TlsConfig:
    """TLS for ``tls/host:port`` endpoints; ``mutual`` makes the listener demand a client cert.

    ``root_ca_certificate`` verifies the other side; ``certificate``/``private_key`` are this
    side's (a listener's server cert, or with ``mutual`` a connector's client cert).
    """

    root_ca_certificate: str = ""
    certificate: str = ""
    private_key: str = ""
    mutual: bool = False
    verify_name_on_connect: bool = True


@dataclass(frozen=True)
class ZenohConfig:
    """One Zenoh session: mode, endpoints, scouting, authentication, pose keys."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = True
    # How long a put may wait for room in the send queue before it is dropped (Zenoh's default
    # is 1 ms, which loses samples whenever the 2-core machine is busy), and the size of the
    # real-time queue in batches (Zenoh's default 2).
    tx_wait_before_drop_us: int = field(default=5000, metadata=bounds(0, 1_000_000))
    tx_queue_real_time: int = field(default=4, metadata=bounds(1, 16))
    auth: AuthConfig = field(default_factory=AuthConfig)
    tls: TlsConfig = field(default_factory=TlsConfig)
    keys: KeyConfig = field(default_factory=KeyConfig)
    # A flight config refuses a session that can reach beyond loopback with no authentication
    # (see :meth:`unauthenticated_reach`) unless this says it is meant.
    allow_unauthenticated: bool = False

    def __post_init__(self) -> None:
        for ep in (*self.connect, *self.listen):
            if "/" not in ep:
                raise ValueError(f"endpoint {ep!r} must look like 'tcp/127.0.0.1:7447'")
        if self.mode == "client" and not self.connect and not self.multicast_scouting:
            raise ValueError("a client needs connect endpoints or multicast scouting")


_LOOPBACK_HOSTS = ("127.", "localhost", "[::1]")


def unauthenticated_reach(cfg: ZenohConfig) -> str | None:
    """Why ``cfg`` would talk to others beyond this machine with nobody authenticated, or None.

    Authenticated means a user/password login or a TLS certificate (mutual TLS). Beyond this
    machine: multicast scouting, or any endpoint whose host is not loopback (a peer with no
    explicit listener listens on every interface)."""
    if cfg.auth.user or cfg.auth.dictionary_file or cfg.tls.certificate:
        return None
    if cfg.multicast_scouting:
        return "multicast scouting is on"
    if cfg.mode != "client" and not cfg.listen:
        return f"a {cfg.mode} with no listen endpoints listens on every interface"
    for ep in (*cfg.connect, *cfg.listen):
        host = ep.split("/", 1)[1]
        if not host.startswith(_LOOPBACK_HOSTS):
            return f"endpoint {ep!r} is not on loopback"
    return None


def zenoh_config(cfg: ZenohConfig) -> zenoh.Config:
    """The :class:`zenoh.Config` of ``cfg``."""
    z = zenoh.Config()
    z.insert_json5("mode", json.dumps(cfg.mode))
    z.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    z.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    z.insert_json5("transport/link/tx/queue/congestion_control/drop/wait_before_drop",
                   json.dumps(cfg.tx_wait_before_drop_us))
    z.insert_json5("transport/link/tx/queue/size/real_time", json.dumps(cfg.tx_queue_real_time))
    # Without explicit listeners a peer keeps Zenoh's default one; give it only when asked.
    if cfg.listen:
        z.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    a = cfg.auth
    if a.user or a.dictionary_file:
        usrpwd: dict[str, str] = {}
        if a.user:
            usrpwd |= {"user": a.user, "password": a.resolved_password()}
        if a.dictionary_file:
            usrpwd["dictionary_file"] = a.dictionary_file
        z.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
    t = cfg.tls
    if t.root_ca_certificate or t.certificate:
        tls: dict[str, object] = {"enable_mtls": t.mutual,
                                  "verify_name_on_connect": t.verify_name_on_connect}
        if t.root_ca_certificate:
            tls["root_ca_certificate"] = t.root_ca_certificate
        if t.certificate:
            # Zenoh takes the listener's and the connector's pair under separate names; one
            # session here is either side, so the same pair serves both.
            tls |= {"listen_certificate": t.certificate, "listen_private_key": t.private_key,
                    "connect_certificate": t.certificate, "connect_private_key": t.private_key}
        z.insert_json5("transport/link/tls", json.dumps(tls))
    return z


def open_session(cfg: ZenohConfig) -> zenoh.Session:
    """Open a Zenoh session (caller closes it)."""
    return zenoh.open(zenoh_config(cfg))


def loopback_config(*, listen_port: int | None = None, connect_ports: Sequence[int] = (),
                    **kw: object) -> ZenohConfig:
    """Peer config on explicit ``tcp/127.0.0.1`` endpoints with scouting off (tests, bench)."""
    return ZenohConfig(
        listen=() if listen_port is None else (f"tcp/127.0.0.1:{listen_port}",),
        connect=tuple(f"tcp/127.0.0.1:{p}" for p in connect_ports),
        multicast_scouting=False, **kw)  # type: ignore[arg-type]


class PosePublisher:
    """Publishes one body's poses on ``<prefix>/<body>/pose``.

    Each instance draws a random ``publisher_id`` and numbers its samples, so subscribers can
    count losses and notice a second publisher on the same key. Express, drop-on-congestion,
    real-time priority: a stale pose is worth less than the next one.
    """

    def __init__(self, session: zenoh.Session, body: str, *, keys: KeyConfig | None = None,
                 publisher_id: int | None = None) -> None:
        self.body = body
        self.key = (keys or KeyConfig()).pose_key(body)
        self.publisher_id = secrets.randbits(64) if publisher_id is None else publisher_id
        self._seq = 0
        self._pub = session.declare_publisher(
            self.key, express=True, congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME)

    def publish(self, t_capture_s: float, p_enu_m: Sequence[float], q_wxyz: Sequence[float],
                v_enu_m_s: Sequence[float] | None = None, *, quality: float = 1.0,
                occluded: bool = False) -> PoseMessage:
        """Publish one pose (ENU m, scalar-first q body FLU → world ENU); return the message."""
        msg = PoseMessage(
            body=self.body, t_capture_s=float(t_capture_s),
            p_enu_m=tuple(float(x) for x in p_enu_m),  # type: ignore[arg-type]
            q_wxyz=tuple(float(x) for x in q_wxyz),  # type: ignore[arg-type]
            v_enu_m_s=None if v_enu_m_s is None else tuple(float(x) for x in v_enu_m_s),  # type: ignore[arg-type]
            quality=quality, occluded=occluded, seq=self._seq, publisher_id=self.publisher_id)
        self._send(msg)
        return msg

    def publish_message(self, msg: PoseMessage) -> PoseMessage:
        """Re-publish a message from elsewhere (bridge, replay) under this publisher's id/seq."""
        if msg.body != self.body:
            raise ValueError(f"message of body {msg.body!r} on publisher of {self.body!r}")
        out = PoseMessage(
            body=msg.body, t_capture_s=msg.t_capture_s, p_enu_m=msg.p_enu_m, q_wxyz=msg.q_wxyz,
            v_enu_m_s=msg.v_enu_m_s, quality=msg.quality, occluded=msg.occluded,
            seq=self._seq, publisher_id=self.publisher_id)
        self._send(out)
        return out

    @property
    def matched(self) -> bool:
        """True once at least one subscriber matches this publisher's key."""
        return bool(self._pub.matching_status.matching)

    def _send(self, msg: PoseMessage) -> None:
        self._pub.put(encode(msg))
        self._seq = (self._seq + 1) % 2**32

    def close(self) -> None:
        self._pub.undeclare()


@dataclass(frozen=True)
class SubscriberCounters:
    """Stream-wide counters (per-body ones are :class:`mocap.streams.tracker.BodyCounters`)."""

    malformed: int        # undecodable payloads, or a body that does not match its key
    handover_dropped: int  # samples that found an asyncio queue full (oldest one dropped)


class PoseSubscriber:
    """Subscribes to every body's pose (or the listed ones) and keeps the latest of each.

    ``clock`` stamps the receive time; it must be the clock the publishers stamp capture
    times with (the monotonic clock on one machine) for ``age_s`` to mean latency.
    ``on_accept`` is called with every accepted sample on the Zenoh thread (keep it short).
    """

    def __init__(self, session: zenoh.Session, *, keys: KeyConfig | None = None,
                 bodies: Sequence[str] | None = None, clock: Clock = time.monotonic,
                 publisher_window_s: float = 1.0, ingest: IngestFn | None = None,
                 on_accept: Callable[[PoseMessage], None] | None = None,
                 max_future_s: float = 0.05) -> None:
        self.keys = keys or KeyConfig()
        self._on_accept = on_accept
        self._clock = clock
        self._lock = threading.Lock()
        self._tracker = PoseTracker(publisher_window_s=publisher_window_s, ingest=ingest,
                                    max_future_s=max_future_s)
        self._queues: list[tuple[asyncio.AbstractEventLoop, asyncio.Queue[PoseMessage]]] = []
        self._handover_dropped = 0
        self._subs = [session.declare_subscriber(self.keys.pose_key(b), self._on_sample)
                      for b in bodies] if bodies else \
            [session.declare_subscriber(self.keys.all_poses_key(), self._on_sample)]

    # Runs on a Zenoh thread.
    def _on_sample(self, sample: zenoh.Sample) -> None:
        t_rx = self._clock()
        try:
            msg = decode(sample.payload.to_bytes())
            if self.keys.body_of(str(sample.key_expr)) != msg.body:
                raise MocapDecodeError(f"body {msg.body!r} on key {sample.key_expr}")
        except (MocapDecodeError, ValueError):
            with self._lock:
                self._tracker.note_malformed()
            return
        msg = msg.received(t_rx)
        with self._lock:
            accepted = self._tracker.update(msg, t_rx)
            queues = list(self._queues) if accepted else []
        if accepted and self._on_accept is not None:
            self._on_accept(msg)  # on the Zenoh thread: must be quick and thread-safe
        for loop, q in queues:
            try:
                loop.call_soon_threadsafe(self._put_latest, q, msg)
            except RuntimeError:  # loop closed: the consumer is gone
                pass

    def _put_latest(self, q: asyncio.Queue[PoseMessage], msg: PoseMessage) -> None:
        # Runs on the event loop. A slow consumer wants the newest pose, not a backlog.
        if q.full():
            q.get_nowait()
            with self._lock:
                self._handover_dropped += 1
        q.put_nowait(msg)

    def queue(self, loop: asyncio.AbstractEventLoop | None = None,
              maxsize: int = 64) -> asyncio.Queue[PoseMessage]:
        """An asyncio queue receiving every accepted sample on ``loop`` (default: running)."""
        loop = loop or asyncio.get_running_loop()
        q: asyncio.Queue[PoseMessage] = asyncio.Queue(maxsize=maxsize)
        with self._lock:
            self._queues.append((loop, q))
        return q

    def latest(self, body: str, now_s: float | None = None) -> LatestSample | None:
        """Last accepted sample of ``body`` with its age (``now_s`` defaults to the clock)."""
        now = self._clock() if now_s is None else now_s
        with self._lock:
            return self._tracker.latest(body, now)

    def multiple_publishers(self, body: str, now_s: float | None = None) -> bool:
        """True while two or more publishers are live on ``body``'s key (for the supervisor)."""
        now = self._clock() if now_s is None else now_s
        with self._lock:
            return self._tracker.multiple_publishers(body, now)

    def suspect(self, body: str, now_s: float | None = None) -> str | None:
        """Why ``body``'s stream looks interfered with, or None (:meth:`PoseTracker.suspect`)."""
        now = self._clock() if now_s is None else now_s
        with self._lock:
            return self._tracker.suspect(body, now)

    def reacquire(self, body: str) -> None:
        """Let the next sample of ``body`` start afresh (:meth:`PoseTracker.reacquire`)."""
        with self._lock:
            self._tracker.reacquire(body)

    def publishers(self, body: str, now_s: float | None = None) -> frozenset[int]:
        now = self._clock() if now_s is None else now_s
        with self._lock:
            return self._tracker.publishers(body, now)

    def bodies(self) -> tuple[str, ...]:
        with self._lock:
            return self._tracker.bodies()

    def body_counters(self, body: str) -> BodyCounters:
        with self._lock:
            return self._tracker.counters(body)

    def counters(self) -> SubscriberCounters:
        with self._lock:
            return SubscriberCounters(malformed=self._tracker.malformed,
                                      handover_dropped=self._handover_dropped)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self._subs = []


def checked_subscriber(session: zenoh.Session, *, keys: KeyConfig, bodies: Sequence[str],
                       clock: Clock = time.monotonic,
                       cfg: PlausibilityConfig | None = None) -> PoseSubscriber:
    """A :class:`PoseSubscriber` with every ingest check of ``cfg`` (future bound included).

    The one way the app subscribes to poses, for the carrier source and the external-vision
    forwarder alike, so no path reads mocap without the same checks."""
    cfg = cfg or PlausibilityConfig()
    return PoseSubscriber(session, keys=keys, bodies=bodies, clock=clock,
                          ingest=PlausibilityCheck(cfg), max_future_s=cfg.max_future_s)
