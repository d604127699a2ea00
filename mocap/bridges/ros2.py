"""ROS 2 interop: geometry_msgs/msg/PoseStamped in CDR, relayed onto our pose keys.

ROS 2 mocap drivers (vrpn_mocap, mocap4r2, motion_capture_tracking) publish PoseStamped;
through zenoh-bridge-ros2dds (key = the topic name without its leading '/') or rmw_zenoh
their samples are Zenoh payloads in CDR. The CDR is read and written by ``rosbags`` (its
type store for ROS 2 Humble; PoseStamped has not changed since Foxy), not by hand: the
``mocap-ros2`` extra. A payload must be exactly one message (plus the padding that its
encapsulation options declare, low two bits of the fourth byte); anything else is refused.

ROS (REP 103) uses the same world ENU / body FLU frames as we do, so only the quaternion order
changes. ROS stamps are on the publisher's clock (usually wall time): :class:`Ros2Relay`
takes the capture time from the local receive time by default, or from the stamp shifted by
``stamp_offset_s``.

    aaal mocap-bridge ros2 ros2.toml      # [ros2] topics = [["vrpn_mocap/follower/pose",
                                          #                   "follower"], ...]; [zenoh]
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import zenoh

from mocap.base.tomlconf import positive
from mocap.bridges.status import StatusBook
from mocap.streams.clock_sync import ClockConfig, ClockSync, offset_source
from mocap.streams.schema import PoseMessage, check_body_name
from mocap.streams.zenoh_io import PosePublisher, ZenohConfig

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


class CdrDecodeError(ValueError):
    """A payload was not a CDR-encoded geometry_msgs/PoseStamped."""


@dataclass(frozen=True)
class PoseStamped:
    """geometry_msgs/PoseStamped with our quaternion order (scalar-first)."""

    stamp_s: float
    frame_id: str
    p_m: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]


_store: Any = None


def _typestore() -> Any:
    global _store
    if _store is None:
        try:
            from rosbags.typesys import Stores, get_typestore
        except ImportError as exc:  # pragma: no cover - the extra is part of .[test]
            raise ImportError("the ROS 2 bridge needs rosbags: pip install 'aaal[mocap-ros2]'"
                              ) from exc
        _store = get_typestore(Stores.ROS2_HUMBLE)
    return _store


def encode_pose_stamped(msg: PoseStamped, *, little_endian: bool = True) -> bytes:
    """CDR bytes of ``msg`` (with the encapsulation header), written by rosbags."""
    ts = _typestore()
    t = ts.types
    sec = math.floor(msg.stamp_s)
    nanosec = int(round((msg.stamp_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    w, x, y, z = msg.q_wxyz
    ros = t[POSE_STAMPED](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id=msg.frame_id),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=msg.p_m[0], y=msg.p_m[1], z=msg.p_m[2]),
            orientation=t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)))
    return bytes(ts.serialize_cdr(ros, POSE_STAMPED, little_endian=little_endian))


def decode_pose_stamped(data: bytes | bytearray | memoryview) -> PoseStamped:
    """Parse CDR (little- or big-endian) PoseStamped; raise :class:`CdrDecodeError`."""
    b = bytes(data)
    if len(b) < 4 or b[0] != 0 or b[1] not in (0, 1):
        raise CdrDecodeError(f"encapsulation header {b[:4].hex()!r} is not plain CDR "
                             "(00 01 = LE or 00 00 = BE)")
    pad = b[3] & 0x03
    if pad:
        if len(b) < 4 + pad or any(b[-pad:]):
            raise CdrDecodeError(f"{pad} padding bytes declared but not present as zeros")
        b = b[:-pad]
    # rosbags does not check the string's terminating NUL; it sits at a fixed place (after
    # the 4-byte header, stamp sec and nanosec, and the u32 length that counts it).
    if len(b) >= 16:
        n = int.from_bytes(b[12:16], "little" if b[1] == 1 else "big")
        if n == 0 or len(b) < 16 + n or b[15 + n] != 0:
            raise CdrDecodeError(f"frame_id of length {n} is not NUL-terminated in "
                                 f"{len(b)} bytes")
    try:
        ros = _typestore().deserialize_cdr(b, POSE_STAMPED)
    except Exception as exc:  # rosbags raises SerdeError (and struct/Unicode errors inside)
        raise CdrDecodeError(f"not a PoseStamped: {exc}") from None
    st, p, q = ros.header.stamp, ros.pose.position, ros.pose.orientation
    if not 0 <= st.nanosec < 1_000_000_000:
        raise CdrDecodeError(f"nanosec {st.nanosec} is out of range")
    return PoseStamped(stamp_s=st.sec + st.nanosec * 1e-9, frame_id=ros.header.frame_id,
                       p_m=(p.x, p.y, p.z), q_wxyz=(q.w, q.x, q.y, q.z))


def to_pose_message(ps: PoseStamped, body: str, t_capture_s: float) -> PoseMessage:
    """Our message for a decoded PoseStamped (quaternion normalised; ROS frames are ENU/FLU)."""
    n = math.sqrt(sum(c * c for c in ps.q_wxyz))
    if not n > 1e-9 or not math.isfinite(n):
        raise CdrDecodeError(f"orientation {ps.q_wxyz!r} is not a rotation")
    return PoseMessage(body=body, t_capture_s=t_capture_s, p_enu_m=ps.p_m,
                       q_wxyz=tuple(c / n for c in ps.q_wxyz))  # type: ignore[arg-type]


class Ros2Relay:
    """Subscribes to a ROS 2 PoseStamped key and republishes it as one body's pose.

    ``time_source="receive"`` stamps capture with the local clock at arrival (safe across
    machines); ``"stamp"`` uses the ROS stamp minus ``stamp_offset_s`` (for a driver whose
    clock is known relative to ours). Refused payloads are counted in ``malformed`` and, when
    given, in ``book`` (reason ``malformed_cdr`` or ``bad_pose``).
    """

    def __init__(self, session: zenoh.Session, ros_key: str, publisher: PosePublisher, *,
                 time_source: Literal["receive", "stamp"] = "receive",
                 stamp_offset_s: float = 0.0, clock: Callable[[], float] = time.monotonic,
                 book: StatusBook | None = None,
                 clock_offset_s: Callable[[], float | None] = lambda: 0.0) -> None:
        self._pub = publisher
        self._time_source = time_source
        self._offset = stamp_offset_s
        self._clock = clock
        self._book = book
        self._clock_offset = clock_offset_s
        self._lock = threading.Lock()
        self.relayed = 0
        self.malformed = 0
        self._sub = session.declare_subscriber(ros_key.lstrip("/"), self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        t_rx = self._clock()
        if self._time_source == "receive":
            offset = self._clock_offset()
            if offset is None:  # a relay off the app's computer, not synced yet
                if self._book is not None:
                    self._book.count("clock_unsynced", body=self._pub.body)
                return
            t_rx += offset
        try:
            ps = decode_pose_stamped(sample.payload.to_bytes())
            t_cap = t_rx if self._time_source == "receive" else ps.stamp_s - self._offset
            msg = to_pose_message(ps, self._pub.body, t_cap)
        except ValueError as exc:
            with self._lock:
                self.malformed += 1
            if self._book is not None:
                reason = "malformed_cdr" if isinstance(exc, CdrDecodeError) and \
                    "rotation" not in str(exc) else "bad_pose"
                self._book.count(reason, body=self._pub.body)
            return
        with self._lock:
            out = self._pub.publish_message(msg)
            self.relayed += 1
        if self._book is not None:
            self._book.published(out.body, out.publisher_id, out.t_capture_s, t_rx)

    def close(self) -> None:
        self._sub.undeclare()


@dataclass(frozen=True)
class Ros2Config:
    """``[ros2]``: which PoseStamped topics feed which bodies, and how they are stamped."""

    # (ROS topic or Zenoh key, body name): vrpn_mocap's topics by default
    topics: tuple[tuple[str, str], ...] = (("vrpn_mocap/follower/pose", "follower"),
                                           ("vrpn_mocap/carrier/pose", "carrier"))
    time_source: Literal["receive", "stamp"] = "receive"
    stamp_offset_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.topics:
            raise ValueError("topics: expected at least one [topic, body] pair")
        for topic, body in self.topics:
            if not topic.strip("/") or set("*$?#").intersection(topic):
                raise ValueError(f"topics: {topic!r} is not a topic name")
            check_body_name(body)
        bodies = [b for _, b in self.topics]
        if len(set(bodies)) != len(bodies):
            raise ValueError(f"topics: a body is fed by two topics: {bodies}")


@dataclass(frozen=True)
class Ros2BridgeConfig:
    """``ros2.toml``: ``[ros2]``, ``[zenoh]``, and the bridge's name in the status."""

    ros2: Ros2Config = field(default_factory=Ros2Config)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    bridge_name: str = "ros2"
    status_period_s: float = field(default=1.0, metadata=positive())


def run_ros2_bridge(cfg: Ros2BridgeConfig, *, seconds: float | None = None,
                    on_status: Callable[[Any], None] | None = None,
                    clock: Callable[[], float] = time.monotonic) -> dict[str, Any]:
    """Relay every configured topic until ``seconds`` pass (or Ctrl-C); return the counts."""
    from mocap.bridges.status import StatusPublisher, StatusTicker
    from mocap.streams.zenoh_io import open_session

    session = open_session(cfg.zenoh)
    book = StatusBook(cfg.bridge_name, "ros2")
    ticker = StatusTicker(book, StatusPublisher(session, cfg.bridge_name, cfg.zenoh.keys),
                          cfg.status_period_s, on_status)
    sync = ClockSync(session, cfg.clock, cfg.zenoh.keys) if cfg.clock.mode == "sync" else None
    offset = offset_source(sync, book)
    relays = [Ros2Relay(session, topic, PosePublisher(session, body, keys=cfg.zenoh.keys),
                        time_source=cfg.ros2.time_source,
                        stamp_offset_s=cfg.ros2.stamp_offset_s, clock=clock, book=book,
                        clock_offset_s=offset)
              for topic, body in cfg.ros2.topics]
    book.set_state("streaming", ", ".join(f"{t} -> {b}" for t, b in cfg.ros2.topics))
    end = None if seconds is None else clock() + seconds
    try:
        while end is None or clock() < end:
            ticker.tick(clock())
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        for r in relays:
            r.close()
        if sync is not None:
            sync.close()
        ticker.final(clock())
        time.sleep(0.05)
        session.close()
    return {"relayed": sum(r.relayed for r in relays),
            "malformed": sum(r.malformed for r in relays), "counters": book.counters()}
