"""OptiTrack NatNet → Zenoh bridge: ``python -m mocap.bridges.natnet --config natnet.toml``.

Motive streams frames of data (message id 7) over UDP, by default to the multicast group
239.255.42.99 on port 1511. This bridge parses NatNet 3.x/4.0 frames (the layout of the NatNet
SDK's packet client: marker sets, unlabeled markers, rigid bodies, skeletons, labeled markers,
force plates, devices, timing), converts each rigid body from Motive's Y-up frame to ENU/FLU
(:mod:`mocap.streams.ingest`), and publishes it with :class:`mocap.streams.zenoh_io.PosePublisher`.

Per rigid body: NatNet's "tracking valid" bit clear → ``occluded``; mean marker error →
``quality = max(0, 1 − error / marker_error_zero_quality_m)``. Capture time: the local receive
time minus Motive's own latency (transmit − mid-exposure stamps, in ticks of
``clock_frequency_hz``) when that frequency is configured, else the receive time.
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from mocap.base.tomlconf import ConfigError, bounds, load, positive
from mocap.streams.ingest import yup_quat_to_enu_flu, yup_vec_to_enu
from mocap.streams.schema import PoseMessage
from mocap.streams.zenoh_io import PosePublisher, ZenohConfig, open_session

NAT_FRAMEOFDATA = 7

_I32 = struct.Struct("<i")
_U16X2 = struct.Struct("<HH")
_RIGID = struct.Struct("<i3f4ffh")  # id, x y z, qx qy qz qw, mean marker error, params
_TIMING = struct.Struct("<IIdQQQhi")  # timecode, sub, timestamp, 3 hi-res stamps, params, end


class NatNetError(ValueError):
    """A datagram was not a NatNet 3.x frame of data (with where parsing stopped)."""


@dataclass(frozen=True)
class RigidBody:
    """One rigid body as Motive sends it: its own frame (Y-up by default), scalar-LAST quat."""

    id: int
    position_m: tuple[float, float, float]
    q_xyzw: tuple[float, float, float, float]
    mean_marker_error_m: float
    tracking_valid: bool


@dataclass(frozen=True)
class NatNetFrame:
    frame_number: int
    rigid_bodies: tuple[RigidBody, ...]
    timestamp_s: float           # Motive's clock, seconds since its start
    stamp_mid_exposure: int      # hi-res ticks
    stamp_transmit: int


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.off = 0

    def take(self, s: struct.Struct, what: str) -> tuple:
        if self.off + s.size > len(self.data):
            raise NatNetError(f"frame ends at byte {len(self.data)} inside {what} "
                              f"(needs {s.size} bytes at {self.off})")
        v = s.unpack_from(self.data, self.off)
        self.off += s.size
        return v

    def count(self, what: str) -> int:
        (n,) = self.take(_I32, what + " count")
        if n < 0 or n > 100_000:
            raise NatNetError(f"{what} count {n} is implausible at byte {self.off - 4}")
        return n

    def skip(self, n: int, what: str) -> None:
        if self.off + n > len(self.data):
            raise NatNetError(f"frame ends at byte {len(self.data)} inside {what}")
        self.off += n

    def cstring(self, what: str) -> str:
        end = self.data.find(b"\0", self.off)
        if end < 0:
            raise NatNetError(f"unterminated {what} at byte {self.off}")
        s = self.data[self.off:end].decode("utf-8", errors="replace")
        self.off = end + 1
        return s


def _rigid_body(r: _Reader) -> RigidBody:
    rb_id, x, y, z, qx, qy, qz, qw, err, params = r.take(_RIGID, "rigid body")
    return RigidBody(rb_id, (x, y, z), (qx, qy, qz, qw), err, bool(params & 0x01))


def parse_frame(datagram: bytes) -> NatNetFrame:
    """Parse one NatNet 3.x frame-of-data datagram (header included)."""
    r = _Reader(bytes(datagram))
    msg_id, n_bytes = r.take(_U16X2, "header")
    if msg_id != NAT_FRAMEOFDATA:
        raise NatNetError(f"message id {msg_id} is not a frame of data ({NAT_FRAMEOFDATA})")
    if n_bytes != len(r.data) - 4:
        raise NatNetError(f"header says {n_bytes} payload bytes, datagram has "
                          f"{len(r.data) - 4}")
    (frame_number,) = r.take(_I32, "frame number")
    for _ in range(r.count("marker set")):
        r.cstring("marker set name")
        r.skip(12 * r.count("marker"), "marker set")
    r.skip(12 * r.count("unlabeled marker"), "unlabeled markers")
    bodies = [_rigid_body(r) for _ in range(r.count("rigid body"))]
    for _ in range(r.count("skeleton")):
        r.take(_I32, "skeleton id")
        for _ in range(r.count("skeleton bone")):
            _rigid_body(r)  # bones are rigid bodies of their own; not bridged
    r.skip(26 * r.count("labeled marker"), "labeled markers")
    for what in ("force plate", "device"):
        for _ in range(r.count(what)):
            r.take(_I32, what + " id")
            for _ in range(r.count(what + " channel")):
                r.skip(4 * r.count(what + " channel frame"), what + " channel data")
    _tc, _tc_sub, t_s, st_exp, _st_rx, st_tx, _params, _eod = r.take(_TIMING, "timing")
    return NatNetFrame(frame_number, tuple(bodies), t_s, st_exp, st_tx)


@dataclass(frozen=True)
class NatNetConfig:
    """Where Motive's stream arrives and how its rigid bodies map onto our bodies."""

    data_port: int = field(default=1511, metadata=bounds(1, 65535))
    bind_address: str = "0.0.0.0"
    multicast_group: str = "239.255.42.99"  # "" for a unicast stream
    up_axis: Literal["y", "z"] = "y"
    # NatNet streaming id → body name; ids not listed are bridged as "rb<id>".
    rigid_bodies: tuple[tuple[int, str], ...] = ()
    only_listed: bool = False
    clock_frequency_hz: float = field(default=0.0, metadata=bounds(0.0, None))
    marker_error_zero_quality_m: float = field(default=0.01, metadata=positive())


def frame_to_poses(frame: NatNetFrame, cfg: NatNetConfig, t_receive_s: float
                   ) -> list[PoseMessage]:
    """Our pose messages (ENU/FLU, scalar-first) for the rigid bodies of one frame."""
    names = dict(cfg.rigid_bodies)
    t_cap = t_receive_s
    if cfg.clock_frequency_hz > 0 and frame.stamp_transmit >= frame.stamp_mid_exposure:
        t_cap -= (frame.stamp_transmit - frame.stamp_mid_exposure) / cfg.clock_frequency_hz
    out = []
    for rb in frame.rigid_bodies:
        if cfg.only_listed and rb.id not in names:
            continue
        qx, qy, qz, qw = rb.q_xyzw
        q = (qw, qx, qy, qz)
        n = sum(c * c for c in q) ** 0.5
        if n < 1e-6:  # Motive sends a zero quaternion for a body never seen
            continue
        q = tuple(c / n for c in q)
        if cfg.up_axis == "y":
            p, q = yup_vec_to_enu(rb.position_m), yup_quat_to_enu_flu(q)  # type: ignore[arg-type]
        else:
            p = rb.position_m
        quality = max(0.0, 1.0 - rb.mean_marker_error_m / cfg.marker_error_zero_quality_m)
        out.append(PoseMessage(body=names.get(rb.id, f"rb{rb.id}"), t_capture_s=t_cap,
                               p_enu_m=p, q_wxyz=q, quality=quality,  # type: ignore[arg-type]
                               occluded=not rb.tracking_valid))
    return out


def open_socket(cfg: NatNetConfig) -> socket.socket:
    """UDP socket receiving Motive's data stream (joined to the multicast group if any)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((cfg.bind_address, cfg.data_port))
    if cfg.multicast_group:
        mreq = socket.inet_aton(cfg.multicast_group) + socket.inet_aton(
            "0.0.0.0" if cfg.bind_address in ("", "0.0.0.0") else cfg.bind_address)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
    return s


@dataclass
class BridgeStats:
    frames: int = 0
    malformed: int = 0
    published: int = 0
    occluded: int = 0


def run_bridge(sock: socket.socket, cfg: NatNetConfig, publish: Callable[[PoseMessage], None],
               *, clock: Callable[[], float] = time.monotonic, max_frames: int | None = None,
               idle_timeout_s: float | None = None) -> BridgeStats:
    """Receive, convert and publish until ``max_frames`` frames or ``idle_timeout_s`` silence."""
    stats = BridgeStats()
    sock.settimeout(idle_timeout_s)
    while max_frames is None or stats.frames < max_frames:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            break
        t_rx = clock()
        try:
            frame = parse_frame(data)
        except NatNetError:
            stats.malformed += 1
            continue
        stats.frames += 1
        for msg in frame_to_poses(frame, cfg, t_rx):
            publish(msg)
            stats.published += 1
            stats.occluded += msg.occluded
    return stats


@dataclass(frozen=True)
class BridgeConfig:
    """``natnet.toml``: the ``[natnet]`` stream and the ``[zenoh]`` session."""

    natnet: NatNetConfig = field(default_factory=NatNetConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mocap.bridges.natnet",
                                 description="Bridge OptiTrack NatNet rigid bodies to Zenoh.")
    ap.add_argument("--config", help="TOML file with [natnet] and [zenoh] tables")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. natnet.data_port=1511")
    ap.add_argument("--frames", type=int, default=None, help="stop after this many frames")
    ap.add_argument("--idle-timeout-s", type=float, default=None,
                    help="stop after this long without a datagram")
    ap.add_argument("--json", action="store_true", help="print the final counts as JSON")
    a = ap.parse_args(argv)
    try:
        cfg = load(BridgeConfig, a.config, a.set)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    session = open_session(cfg.zenoh)
    pubs: dict[str, PosePublisher] = {}

    def publish(msg: PoseMessage) -> None:
        if msg.body not in pubs:
            pubs[msg.body] = PosePublisher(session, msg.body, keys=cfg.zenoh.keys)
        pubs[msg.body].publish_message(msg)

    sock = open_socket(cfg.natnet)
    if not a.json:
        print(f"natnet: listening on udp {cfg.natnet.bind_address}:{cfg.natnet.data_port}"
              f"{' group ' + cfg.natnet.multicast_group if cfg.natnet.multicast_group else ''}",
              flush=True)
    try:
        stats = run_bridge(sock, cfg.natnet, publish, max_frames=a.frames,
                           idle_timeout_s=a.idle_timeout_s)
    except KeyboardInterrupt:
        stats = None
    finally:
        sock.close()
        time.sleep(0.05)  # let express puts leave before the session closes
        session.close()
    if stats is not None:
        figures = {"frames": stats.frames, "malformed": stats.malformed,
                   "published": stats.published, "occluded": stats.occluded}
        print(json.dumps(figures) if a.json else
              " ".join(f"{k} {v}" for k, v in figures.items()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
