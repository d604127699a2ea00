"""NatNet packets built byte by byte from the NatNet SDK's layouts (no Motive here).

Independent of :mod:`mocap.bridges.natnet_wire` on purpose: the tests compare what the parser
reads from these bytes with what OptiTrack's own decoder (``natnetsdk``) reads.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

# (id, (x, y, z), (qx, qy, qz, qw), mean marker error m, tracking valid)
Body = tuple[int, tuple[float, float, float], tuple[float, float, float, float], float, bool]


def _sized(version: tuple[int, int], count: int, body: bytes) -> bytes:
    """A frame section: count, then (4.1+) its byte count, then its bytes."""
    out = struct.pack("<i", count)
    if version >= (4, 1):
        out += struct.pack("<i", len(body))
    return out + body


def _rb(b: Body) -> bytes:
    rb_id, xyz, q, err, valid = b
    return struct.pack("<i3f4ffh", rb_id, *xyz, *q, err, 1 if valid else 0)


def frame(version: tuple[int, int], bodies: Sequence[Body], *, frame_number: int = 1,
          mid_exposure: int = 1_000_000, transmit: int = 1_040_000, params: int = 0,
          extras: bool = True, end_tag: bool = True) -> bytes:
    """A NAT_FRAMEOFDATA datagram of ``version`` with every section filled when ``extras``."""
    p = struct.pack("<i", frame_number)
    ms = b"carrier_ms\0" + struct.pack("<i", 2) + struct.pack("<6f", *range(6)) if extras else b""
    p += _sized(version, 1 if extras else 0, ms)
    p += _sized(version, 1 if extras else 0, struct.pack("<3f", 9, 9, 9) if extras else b"")
    p += _sized(version, len(bodies), b"".join(_rb(b) for b in bodies))
    sk = b""
    if extras:  # one skeleton with one bone
        sk = struct.pack("<ii", 50, 1) + _rb((51, (0, 0, 0), (0, 0, 0, 1), 0.0, True))
    p += _sized(version, 1 if extras else 0, sk)
    if version >= (4, 1):
        asset = b""
        if extras:  # one asset: one rigid body, one marker
            asset = struct.pack("<ii", 70, 1) + _rb((71, (1, 1, 1), (0, 0, 0, 1), 0.002, True))
            asset += struct.pack("<i", 1) + struct.pack("<i3ffhf", 72, 1, 2, 3, 0.01, 0, 0.0)
        p += _sized(version, 1 if extras else 0, asset)
    lm = struct.pack("<i3ffhf", 1, 0, 0, 0, 0.01, 0, 0.0) * 2 if extras else b""
    p += _sized(version, 2 if extras else 0, lm)
    fp = struct.pack("<iii", 3, 1, 2) + struct.pack("<2f", 1.0, 2.0) if extras else b""
    p += _sized(version, 1 if extras else 0, fp)
    dev = struct.pack("<iii", 4, 1, 1) + struct.pack("<f", 5.0) if extras else b""
    p += _sized(version, 1 if extras else 0, dev)
    p += struct.pack("<II", 0, 0) + struct.pack("<d", 12.25)
    p += struct.pack("<QQQ", mid_exposure, mid_exposure + 10, transmit)
    if version[0] >= 4:
        p += struct.pack("<II", 1000, 250)  # precision timestamp
    p += struct.pack("<h", params)
    if end_tag:
        p += struct.pack("<i", 0)
    return struct.pack("<HH", 7, len(p)) + p


def _rb_desc(version: tuple[int, int], rb_id: int, name: str, n_markers: int = 2) -> bytes:
    d = name.encode() + b"\0" + struct.pack("<ii3f", rb_id, -1, 0, 0, 0)
    d += struct.pack("<i", n_markers)
    d += struct.pack("<3f", 0.1, 0, 0) * n_markers + struct.pack("<i", 0) * n_markers
    if version[0] >= 4:
        d += b"".join(f"{name}_m{i}\0".encode() for i in range(n_markers))
    return d


def modeldef(version: tuple[int, int], bodies: Sequence[tuple[int, str]], *,
             extras: bool = True) -> bytes:
    """A NAT_MODELDEF datagram: a marker set, the rigid bodies, and (4.1+) a camera."""
    descs: list[tuple[int, bytes]] = []
    if extras:
        descs.append((0, b"all\0" + struct.pack("<i", 2) + b"m1\0m2\0"))
    descs += [(1, _rb_desc(version, i, n)) for i, n in bodies]
    if extras:
        descs.append((5, b"cam1\0" + struct.pack("<7f", 0, 0, 3, 0, 0, 0, 1)))
    p = struct.pack("<i", len(descs))
    for kind, d in descs:
        p += struct.pack("<i", kind)
        if version >= (4, 1):
            p += struct.pack("<i", len(d))
        p += d
    return struct.pack("<HH", 5, len(p)) + p


def server_info(natnet: tuple[int, int, int, int], *, clock_hz: int = 10_000_000,
                data_port: int = 1511, multicast: bool = False,
                app: str = "Motive") -> bytes:
    """NAT_SERVERINFO (sSender_Server): name, versions, clock frequency, data port, group."""
    p = app.encode().ljust(256, b"\0") + bytes((3, 1, 0, 0)) + bytes(natnet)
    p += struct.pack("<QH?4B", clock_hz, data_port, multicast, 239, 255, 42, 99)
    return struct.pack("<HH", 1, len(p)) + p
