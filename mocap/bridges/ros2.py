"""ROS 2 interop: geometry_msgs/msg/PoseStamped in CDR, and a relay onto our pose keys.

ROS 2 mocap drivers (vrpn_mocap, mocap4r2, motion_capture_tracking) publish PoseStamped; through
zenoh-bridge-ros2dds (key = the topic name without its leading '/') or rmw_zenoh their samples
are Zenoh payloads in CDR: a 4-byte encapsulation header (``00 01 00 00`` = CDR little-endian),
then, aligned from the end of that header::

    int32  header.stamp.sec
    uint32 header.stamp.nanosec
    uint32 len(frame_id) + 1, frame_id bytes, NUL      (string)
    pad to 8
    float64 position.x, .y, .z
    float64 orientation.x, .y, .z, .w                  (scalar LAST in ROS)

ROS (REP 103) uses the same world ENU / body FLU frames as we do, so only the quaternion order
changes. ROS stamps are on the publisher's clock (usually wall time): :class:`Ros2Relay`
takes the capture time either from the stamp shifted by ``stamp_offset_s`` or, by default,
from the local receive time.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import zenoh

from mocap.streams.schema import PoseMessage
from mocap.streams.zenoh_io import PosePublisher

_ENCAP_CDR_LE = b"\x00\x01\x00\x00"
_ENCAP_CDR_BE = b"\x00\x00\x00\x00"


class CdrDecodeError(ValueError):
    """A payload was not a CDR-encoded geometry_msgs/PoseStamped."""


@dataclass(frozen=True)
class PoseStamped:
    """geometry_msgs/PoseStamped with our quaternion order (scalar-first)."""

    stamp_s: float
    frame_id: str
    p_m: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]


def _pad(n: int, align: int) -> int:
    return (-n) % align


def encode_pose_stamped(msg: PoseStamped) -> bytes:
    """CDR little-endian bytes of ``msg`` (with the encapsulation header)."""
    sec = int(msg.stamp_s // 1)
    nanosec = int(round((msg.stamp_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    name = msg.frame_id.encode("utf-8") + b"\0"
    body = struct.pack("<iII", sec, nanosec, len(name)) + name
    body += b"\0" * _pad(len(body), 8)
    w, x, y, z = msg.q_wxyz
    body += struct.pack("<7d", *msg.p_m, x, y, z, w)
    return _ENCAP_CDR_LE + body


def decode_pose_stamped(data: bytes | bytearray | memoryview) -> PoseStamped:
    """Parse CDR (little- or big-endian) PoseStamped; raise :class:`CdrDecodeError`."""
    b = bytes(data)
    if len(b) < 4 or b[:2] not in (_ENCAP_CDR_LE[:2], _ENCAP_CDR_BE[:2]):
        raise CdrDecodeError(f"encapsulation header {b[:4].hex()!r} is not plain CDR "
                             "(00 01 = LE or 00 00 = BE)")
    e = "<" if b[:2] == _ENCAP_CDR_LE[:2] else ">"
    body = b[4:]
    if len(body) < 12:
        raise CdrDecodeError(f"{len(body)} bytes after the header, too short for a header")
    sec, nanosec, n = struct.unpack_from(e + "iII", body, 0)
    if n == 0 or 12 + n > len(body):
        raise CdrDecodeError(f"frame_id length {n} does not fit in {len(body)} bytes")
    raw = body[12:12 + n]
    if raw[-1:] != b"\0":
        raise CdrDecodeError("frame_id is not NUL-terminated")
    try:
        frame_id = raw[:-1].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CdrDecodeError(f"frame_id is not UTF-8: {exc}") from None
    off = 12 + n
    off += _pad(off, 8)
    # Trailing bytes are allowed: DDS pads samples to 4 bytes.
    if off + 56 > len(body):
        raise CdrDecodeError(f"pose needs 56 bytes at {off}, payload has {len(body)}")
    px, py, pz, qx, qy, qz, qw = struct.unpack_from(e + "7d", body, off)
    if nanosec >= 1_000_000_000:
        raise CdrDecodeError(f"nanosec {nanosec} is out of range")
    return PoseStamped(stamp_s=sec + nanosec * 1e-9, frame_id=frame_id, p_m=(px, py, pz),
                       q_wxyz=(qw, qx, qy, qz))


def to_pose_message(ps: PoseStamped, body: str, t_capture_s: float) -> PoseMessage:
    """Our message for a decoded PoseStamped (quaternion normalised; ROS frames are ENU/FLU)."""
    n = sum(c * c for c in ps.q_wxyz) ** 0.5
    if not n > 1e-9:
        raise CdrDecodeError(f"orientation {ps.q_wxyz!r} is not a rotation")
    return PoseMessage(body=body, t_capture_s=t_capture_s, p_enu_m=ps.p_m,
                       q_wxyz=tuple(c / n for c in ps.q_wxyz))  # type: ignore[arg-type]


class Ros2Relay:
    """Subscribes to a ROS 2 PoseStamped key and republishes it as one body's pose.

    ``time_source="receive"`` stamps capture with the local clock at arrival (safe across
    machines); ``"stamp"`` uses the ROS stamp minus ``stamp_offset_s`` (for a driver whose
    clock is known relative to ours).
    """

    def __init__(self, session: zenoh.Session, ros_key: str, publisher: PosePublisher, *,
                 time_source: Literal["receive", "stamp"] = "receive",
                 stamp_offset_s: float = 0.0, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self._pub = publisher
        self._time_source = time_source
        self._offset = stamp_offset_s
        self._clock = clock
        self._lock = threading.Lock()
        self.relayed = 0
        self.malformed = 0
        self._sub = session.declare_subscriber(ros_key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        t_rx = self._clock()
        try:
            ps = decode_pose_stamped(sample.payload.to_bytes())
            t_cap = t_rx if self._time_source == "receive" else ps.stamp_s - self._offset
            msg = to_pose_message(ps, self._pub.body, t_cap)
        except ValueError:
            with self._lock:
                self.malformed += 1
            return
        with self._lock:
            self._pub.publish_message(msg)
            self.relayed += 1

    def close(self) -> None:
        self._sub.undeclare()
