"""NatNet 3.0–4.x on the wire: frames of data, model definitions, server info, client packets.

Pure: bytes in, frozen dataclasses out; every malformed datagram raises :class:`NatNetError`
saying where parsing stopped. The layouts are those of OptiTrack's NatNet SDK 4.1 (its Python
client, the ``natnetsdk`` package, is the tests' oracle; its C header ``NatNetTypes.h`` gives
``sSender_Server``). Every packet is ``u16 message id, u16 payload bytes, payload``.

Version differences handled here (``version`` is ``(major, minor)``):

* 3.0+: rigid bodies are ``id, xyz, q_xyzw, mean marker error, params`` (bit 0 = tracking
  valid); labeled markers carry a residual; the suffix has three 64-bit hi-res stamps.
* 4.0+: the suffix also carries the precision timestamp (two ``u32``).
* 4.1+ (Motive 3.1+): every frame section's count is followed by its byte count, an asset
  section sits between skeletons and labeled markers, and every model definition carries its
  byte count. The byte counts are checked, so a frame of another version is refused rather
  than misread.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

# Supported stream versions: 3.0 up to (not including) 5.0.
MIN_VERSION = (3, 0)
MAX_VERSION_EXCL = (5, 0)

# Model-definition data types (sDataDescriptions).
DESC_MARKERSET, DESC_RIGIDBODY, DESC_SKELETON = 0, 1, 2
DESC_FORCEPLATE, DESC_DEVICE, DESC_CAMERA, DESC_ASSET = 3, 4, 5, 6

# Frame suffix params: bit 1 = "tracked models changed" (the asset list changed in Motive).
FRAME_MODELS_CHANGED = 0x02

_HDR = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_RIGID = struct.Struct("<i3f4ffh")   # id, x y z, qx qy qz qw, mean marker error, params
_ASSET_RB = _RIGID                   # same layout inside assets
_ASSET_MARKER = struct.Struct("<i3ffhf")  # id, xyz, size, params, residual
_LABELED = struct.Struct("<i3ffhf")  # id, xyz, size, params, residual (3.0+)
_STAMPS = struct.Struct("<IIdQQQ")   # timecode, sub, timestamp, mid-exposure, received, transmit
_PRECISION = struct.Struct("<II")
_PARAMS = struct.Struct("<h")
_SENDER = struct.Struct("<256s4B4B")
_SENDER_SERVER = struct.Struct("<QH?4B")  # clock frequency, data port, multicast, group
_MAX_COUNT = 100_000


class NatNetError(ValueError):
    """A datagram was not a well-formed NatNet packet of the expected version."""


Version = tuple[int, int]


def check_version(version: Version) -> Version:
    """``version`` if this module can parse it, else :class:`NatNetError`."""
    if not (MIN_VERSION <= tuple(version) < MAX_VERSION_EXCL):
        raise NatNetError(f"NatNet {version[0]}.{version[1]} is not supported "
                          f"(3.0 up to 4.x)")
    return (int(version[0]), int(version[1]))


def parse_version(text: str) -> Version:
    """``"4.1"`` → ``(4, 1)``; :class:`NatNetError` if malformed or unsupported."""
    try:
        major, minor = (int(p) for p in text.split(".")[:2])
    except ValueError:
        raise NatNetError(f"NatNet version {text!r} is not of the form MAJOR.MINOR") from None
    return check_version((major, minor))


def _has_sizes(version: Version) -> bool:
    return tuple(version) >= (4, 1)


@dataclass(frozen=True)
class RigidBody:
    """One rigid body as Motive sends it: its own frame (Y- or Z-up), scalar-LAST quat."""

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
    stamp_mid_exposure: int      # hi-res ticks (ServerInfo.clock_frequency_hz per second)
    stamp_transmit: int
    params: int = 0              # suffix flags; FRAME_MODELS_CHANGED when assets changed

    @property
    def models_changed(self) -> bool:
        return bool(self.params & FRAME_MODELS_CHANGED)


@dataclass(frozen=True)
class ServerInfo:
    """NAT_SERVERINFO: the answer to NAT_CONNECT (``sSender_Server``)."""

    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_frequency_hz: int = 0      # 0 when the server sent only the common part
    data_port: int = 0
    multicast: bool = False
    multicast_group: str = ""


@dataclass(frozen=True)
class ModelDefs:
    """NAT_MODELDEF, reduced to what the bridge uses: rigid-body streaming id → asset name."""

    rigid_bodies: tuple[tuple[int, str], ...]


class _Reader:
    def __init__(self, data: bytes, start: int = 0) -> None:
        self.data = data
        self.off = start

    def take(self, s: struct.Struct, what: str) -> tuple:
        if self.off + s.size > len(self.data):
            raise NatNetError(f"packet ends at byte {len(self.data)} inside {what} "
                              f"(needs {s.size} bytes at {self.off})")
        v = s.unpack_from(self.data, self.off)
        self.off += s.size
        return v

    def i32(self, what: str) -> int:
        return int(self.take(_I32, what)[0])

    def count(self, what: str) -> int:
        n = self.i32(what + " count")
        if not 0 <= n <= _MAX_COUNT:
            raise NatNetError(f"{what} count {n} is implausible at byte {self.off - 4}")
        return n

    def skip(self, n: int, what: str) -> None:
        if n < 0 or self.off + n > len(self.data):
            raise NatNetError(f"packet ends at byte {len(self.data)} inside {what}")
        self.off += n

    def cstring(self, what: str) -> str:
        end = self.data.find(b"\0", self.off)
        if end < 0:
            raise NatNetError(f"unterminated {what} at byte {self.off}")
        s = self.data[self.off:end].decode("utf-8", errors="replace")
        self.off = end + 1
        return s


class _Section:
    """A frame section: its count, and from 4.1 its byte count, checked when it closes."""

    def __init__(self, r: _Reader, version: Version, what: str) -> None:
        self.r, self.what = r, what
        self.n = r.count(what)
        self.size = r.i32(what + " byte count") if _has_sizes(version) else None
        if self.size is not None and (self.size < 0 or r.off + self.size > len(r.data)):
            raise NatNetError(f"{what} byte count {self.size} runs past the packet end")
        self.start = r.off

    def close(self) -> None:
        if self.size is not None and self.r.off - self.start != self.size:
            raise NatNetError(f"{self.what} section is {self.r.off - self.start} bytes, its "
                              f"byte count says {self.size} (another NatNet version?)")


def _rigid_body(r: _Reader) -> RigidBody:
    rb_id, x, y, z, qx, qy, qz, qw, err, params = r.take(_RIGID, "rigid body")
    return RigidBody(rb_id, (x, y, z), (qx, qy, qz, qw), err, bool(params & 0x01))


def _header(data: bytes, expect: int) -> _Reader:
    r = _Reader(bytes(data))
    msg_id, n_bytes = r.take(_HDR, "header")
    if msg_id != expect:
        raise NatNetError(f"message id {msg_id} is not the expected {expect}")
    if n_bytes != len(r.data) - 4:
        raise NatNetError(f"header says {n_bytes} payload bytes, datagram has "
                          f"{len(r.data) - 4}")
    return r


def message_id(data: bytes) -> int:
    """The message id of a datagram (:class:`NatNetError` if shorter than a header)."""
    if len(data) < 4:
        raise NatNetError(f"datagram of {len(data)} bytes is shorter than a NatNet header")
    return int(_HDR.unpack_from(data)[0])


def parse_frame(datagram: bytes, version: Version = (3, 0)) -> NatNetFrame:
    """Parse one NAT_FRAMEOFDATA datagram (header included) of stream ``version``."""
    version = check_version(version)
    r = _header(datagram, NAT_FRAMEOFDATA)
    frame_number = r.i32("frame number")
    s = _Section(r, version, "marker set")
    for _ in range(s.n):
        r.cstring("marker set name")
        r.skip(12 * r.count("marker"), "marker set")
    s.close()
    s = _Section(r, version, "unlabeled marker")
    r.skip(12 * s.n, "unlabeled markers")
    s.close()
    s = _Section(r, version, "rigid body")
    bodies = tuple(_rigid_body(r) for _ in range(s.n))
    s.close()
    s = _Section(r, version, "skeleton")
    for _ in range(s.n):
        r.i32("skeleton id")
        for _ in range(r.count("skeleton bone")):
            _rigid_body(r)  # bones are rigid bodies of their own; not bridged
    s.close()
    if _has_sizes(version):
        s = _Section(r, version, "asset")
        for _ in range(s.n):
            r.i32("asset id")
            r.skip(_ASSET_RB.size * r.count("asset rigid body"), "asset rigid bodies")
            r.skip(_ASSET_MARKER.size * r.count("asset marker"), "asset markers")
        s.close()
    s = _Section(r, version, "labeled marker")
    r.skip(_LABELED.size * s.n, "labeled markers")
    s.close()
    for what in ("force plate", "device"):
        s = _Section(r, version, what)
        for _ in range(s.n):
            r.i32(what + " id")
            for _ in range(r.count(what + " channel")):
                r.skip(4 * r.count(what + " channel frame"), what + " channel data")
        s.close()
    _tc, _tc_sub, t_s, st_exp, _st_rx, st_tx = r.take(_STAMPS, "timing")
    if version[0] >= 4:
        r.take(_PRECISION, "precision timestamp")
    (params,) = r.take(_PARAMS, "frame params")
    # The SDK's sender ends the frame with a 4-byte end-of-data tag; anything else is not ours.
    if len(r.data) - r.off not in (0, 4):
        raise NatNetError(f"{len(r.data) - r.off} bytes left after the frame "
                          "(another NatNet version?)")
    return NatNetFrame(frame_number, bodies, t_s, st_exp, st_tx, params & 0xFFFF)


def parse_server_info(datagram: bytes) -> ServerInfo:
    """Parse NAT_SERVERINFO (the reply to NAT_CONNECT)."""
    r = _header(datagram, NAT_SERVERINFO)
    raw_name, *v = r.take(_SENDER, "server name and versions")
    name = raw_name.split(b"\0", 1)[0].decode("utf-8", errors="replace")
    info = ServerInfo(name, tuple(v[:4]), tuple(v[4:]))  # type: ignore[arg-type]
    if len(r.data) - r.off >= _SENDER_SERVER.size:
        freq, port, mc, *group = r.take(_SENDER_SERVER, "connection info")
        info = ServerInfo(name, info.app_version, info.natnet_version, int(freq), int(port),
                          bool(mc), ".".join(str(g) for g in group))
    return info


def _rigid_body_description(r: _Reader, version: Version) -> tuple[int, str]:
    name = r.cstring("rigid body name")
    rb_id = r.i32("rigid body id")
    r.i32("parent id")
    r.skip(12, "rigid body offset")
    n = r.count("rigid body marker")
    r.skip(16 * n, "rigid body marker offsets and labels")
    if version[0] >= 4:
        for _ in range(n):
            r.cstring("rigid body marker name")
    return rb_id, name


def parse_modeldefs(datagram: bytes, version: Version) -> ModelDefs:
    """Parse NAT_MODELDEF into the rigid bodies' ids and names.

    From 4.1 every description carries its byte count, so descriptions of other kinds (force
    plates, devices, cameras, assets) are stepped over. Before 4.1 only marker sets, rigid
    bodies, skeletons and cameras can be stepped over; any other kind raises.
    """
    version = check_version(version)
    r = _header(datagram, NAT_MODELDEF)
    bodies: list[tuple[int, str]] = []
    for _ in range(r.count("data description")):
        kind = r.i32("data description type")
        size = r.i32("data description byte count") if _has_sizes(version) else None
        start = r.off
        if size is not None and (size < 0 or start + size > len(r.data)):
            raise NatNetError(f"description byte count {size} runs past the packet end")
        if kind == DESC_RIGIDBODY:
            bodies.append(_rigid_body_description(r, version))
        elif kind == DESC_MARKERSET:
            r.cstring("marker set name")
            for _ in range(r.count("marker set marker")):
                r.cstring("marker name")
        elif kind == DESC_SKELETON:
            r.cstring("skeleton name")
            r.i32("skeleton id")
            for _ in range(r.count("skeleton bone")):
                _rigid_body_description(r, version)  # bones are not bridged
        elif kind == DESC_CAMERA:
            r.cstring("camera name")
            r.skip(28, "camera pose")
        elif size is not None:
            r.skip(size, f"data description of type {kind}")
        else:
            raise NatNetError(f"cannot step over a data description of type {kind} before "
                              "NatNet 4.1 (no byte count)")
        if size is not None and r.off - start != size:
            raise NatNetError(f"data description of type {kind} is {r.off - start} bytes, "
                              f"its byte count says {size}")
    if r.off != len(r.data):
        raise NatNetError(f"{len(r.data) - r.off} bytes left after the model definitions")
    ids = [i for i, _ in bodies]
    if len(set(ids)) != len(ids):
        raise NatNetError(f"model definitions repeat a rigid body id: {sorted(ids)}")
    return ModelDefs(tuple(bodies))


# ------------------------------------------------------------------------- client packets


def connect_packet(version: Version = (4, 1)) -> bytes:
    """NAT_CONNECT as the SDK sends it: "Ping", the client's NatNet version at 265..268."""
    body = bytearray(270)
    body[0:4] = b"Ping"
    body[265:267] = bytes(version[:2])
    body += b"\0"
    return _HDR.pack(NAT_CONNECT, len(body)) + bytes(body)


def request_packet(message: int) -> bytes:
    """A request without arguments (NAT_REQUEST_MODELDEF, NAT_KEEPALIVE)."""
    return _HDR.pack(message, 0) + b"\0"
