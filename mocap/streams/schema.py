"""The mocap pose message: one rigid body's pose at one capture time, and its wire forms.

Frames and units follow the project (docs/DESIGN.md): position in world ENU metres, attitude a
scalar-first unit quaternion ``(w, x, y, z)`` rotating body FLU into world ENU, velocity ENU m/s.
Times are float seconds of the monotonic clock of the machine that stamps them; on one machine
(stub world, bench, dry run) every process shares ``CLOCK_MONOTONIC``, so ``t_receive_s -
t_capture_s`` is the transport latency.

Binary form (little-endian, version 1)::

    magic  "AM"        2 bytes
    version            u8   (= 1)
    flags              u8   bit0 velocity present, bit1 occluded
    seq                u32  per-publisher sequence number (wraps)
    publisher_id       u64  random per publisher instance (second-publisher detection)
    t_capture_s        f64
    t_receive_s        f64  NaN on the wire until a subscriber stamps it
    p_enu_m            3 x f64
    q_wxyz             4 x f64
    v_enu_m_s          3 x f64  zeros when absent
    quality            f32  in [0, 1], 1 = best (mocap residual mapped by the bridge)
    name_len           u8
    body               name_len bytes, UTF-8

The JSON form (:func:`to_json` / :func:`from_json`) carries the same fields by name, for logs
and debugging. Both decoders raise :class:`MocapDecodeError` naming what was wrong.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field, replace
from typing import Any

SCHEMA_VERSION = 1
MAGIC = b"AM"

_FLAG_VELOCITY = 0x01
_FLAG_OCCLUDED = 0x02
_KNOWN_FLAGS = _FLAG_VELOCITY | _FLAG_OCCLUDED

_HEADER = struct.Struct("<2sBBIQdd3d4d3dfB")
HEADER_SIZE = _HEADER.size

# A unit quaternion on the wire may carry float noise from the source; beyond this it is refused.
_QUAT_NORM_TOL = 1e-3
# Characters with a meaning in Zenoh key expressions may not appear in a body name.
_FORBIDDEN_NAME_CHARS = set("/*$?#")

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class MocapDecodeError(ValueError):
    """A payload was not a valid pose message; ``str()`` says which part and why."""


def check_body_name(body: str) -> str:
    """Return ``body`` if it can be one chunk of a key expression, else raise ``ValueError``."""
    if not body or len(body.encode("utf-8")) > 255:
        raise ValueError(f"body name {body!r} must be 1..255 UTF-8 bytes")
    bad = _FORBIDDEN_NAME_CHARS.intersection(body)
    if bad or body != body.strip():
        raise ValueError(f"body name {body!r} may not contain {''.join(sorted(bad)) or 'spaces'}"
                         " at its ends or any of / * $ ? #")
    return body


@dataclass(frozen=True)
class PoseMessage:
    """One mocap sample of rigid body ``body``, captured at ``t_capture_s``.

    ``q_wxyz`` is scalar-first, unit, body FLU → world ENU. ``v_enu_m_s`` is ``None`` when the
    source does not measure velocity. ``occluded`` is set by a source that still reports a
    (predicted or last) pose while the body is not seen; consumers must not trust such a pose.
    ``t_receive_s`` is ``None`` until a subscriber stamps it (:meth:`received`).
    """

    body: str
    t_capture_s: float
    p_enu_m: Vec3
    q_wxyz: Quat
    v_enu_m_s: Vec3 | None = None
    quality: float = 1.0
    occluded: bool = False
    seq: int = 0
    publisher_id: int = 0
    t_receive_s: float | None = None
    version: int = field(default=SCHEMA_VERSION)

    def __post_init__(self) -> None:
        check_body_name(self.body)
        _check_finite("t_capture_s", (self.t_capture_s,))
        _check_finite("p_enu_m", self.p_enu_m, 3)
        _check_finite("q_wxyz", self.q_wxyz, 4)
        n = math.sqrt(sum(c * c for c in self.q_wxyz))
        if abs(n - 1.0) > _QUAT_NORM_TOL:
            raise ValueError(f"q_wxyz {self.q_wxyz!r} is not a unit quaternion (norm {n:.6f})")
        if self.v_enu_m_s is not None:
            _check_finite("v_enu_m_s", self.v_enu_m_s, 3)
        if not (0.0 <= self.quality <= 1.0):
            raise ValueError(f"quality {self.quality!r} is out of range, expected [0, 1]")
        if not (0 <= self.seq < 2**32):
            raise ValueError(f"seq {self.seq!r} is out of range, expected [0, 2**32)")
        if not (0 <= self.publisher_id < 2**64):
            raise ValueError(f"publisher_id {self.publisher_id!r} is out of range, expected u64")
        if self.t_receive_s is not None:
            _check_finite("t_receive_s", (self.t_receive_s,))
        if self.version != SCHEMA_VERSION:
            raise ValueError(f"version {self.version!r} is not supported, expected "
                             f"{SCHEMA_VERSION}")

    def received(self, t_receive_s: float) -> PoseMessage:
        """The same sample stamped with the time it was received."""
        return replace(self, t_receive_s=t_receive_s)

    def age_s(self, now_s: float) -> float:
        """Seconds since capture, on the clock that stamped ``t_capture_s``."""
        return now_s - self.t_capture_s


def _check_finite(name: str, values: tuple[float, ...], n: int | None = None) -> None:
    if n is not None and len(values) != n:
        raise ValueError(f"{name} {values!r} must have {n} components")
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
        raise ValueError(f"{name} {values!r} must be finite numbers")


# ----------------------------------------------------------------------------- binary form


def encode(msg: PoseMessage) -> bytes:
    """Compact binary form (see the module docstring); ~120 bytes for a short body name."""
    flags = (_FLAG_VELOCITY if msg.v_enu_m_s is not None else 0) | \
        (_FLAG_OCCLUDED if msg.occluded else 0)
    v = msg.v_enu_m_s if msg.v_enu_m_s is not None else (0.0, 0.0, 0.0)
    name = msg.body.encode("utf-8")
    t_rx = math.nan if msg.t_receive_s is None else msg.t_receive_s
    return _HEADER.pack(MAGIC, SCHEMA_VERSION, flags, msg.seq, msg.publisher_id,
                        msg.t_capture_s, t_rx, *msg.p_enu_m, *msg.q_wxyz, *v,
                        msg.quality, len(name)) + name


def decode(payload: bytes | bytearray | memoryview) -> PoseMessage:
    """Parse the binary form; raise :class:`MocapDecodeError` on any malformed payload."""
    data = bytes(payload)
    if len(data) < HEADER_SIZE:
        raise MocapDecodeError(f"payload of {len(data)} bytes is shorter than the "
                               f"{HEADER_SIZE}-byte header")
    (magic, version, flags, seq, pub_id, t_cap, t_rx, px, py, pz, qw, qx, qy, qz,
     vx, vy, vz, quality, name_len) = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise MocapDecodeError(f"magic {magic!r} is not {MAGIC!r}: not a pose message")
    if version != SCHEMA_VERSION:
        raise MocapDecodeError(f"schema version {version} is not supported, expected "
                               f"{SCHEMA_VERSION}")
    if flags & ~_KNOWN_FLAGS:
        raise MocapDecodeError(f"unknown flag bits 0x{flags & ~_KNOWN_FLAGS:02x}")
    if len(data) != HEADER_SIZE + name_len:
        raise MocapDecodeError(f"payload of {len(data)} bytes, expected "
                               f"{HEADER_SIZE + name_len} for a {name_len}-byte body name")
    try:
        body = data[HEADER_SIZE:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MocapDecodeError(f"body name is not UTF-8: {exc}") from None
    try:
        return PoseMessage(
            body=body, t_capture_s=t_cap, p_enu_m=(px, py, pz), q_wxyz=(qw, qx, qy, qz),
            v_enu_m_s=(vx, vy, vz) if flags & _FLAG_VELOCITY else None,
            quality=quality, occluded=bool(flags & _FLAG_OCCLUDED), seq=seq,
            publisher_id=pub_id, t_receive_s=None if math.isnan(t_rx) else t_rx)
    except ValueError as exc:
        raise MocapDecodeError(str(exc)) from None


# ------------------------------------------------------------------------------- JSON form


def to_dict(msg: PoseMessage) -> dict[str, Any]:
    """Plain dict of the message (JSON-serialisable)."""
    return {
        "version": msg.version, "body": msg.body, "seq": msg.seq,
        "publisher_id": msg.publisher_id, "t_capture_s": msg.t_capture_s,
        "t_receive_s": msg.t_receive_s, "p_enu_m": list(msg.p_enu_m),
        "q_wxyz": list(msg.q_wxyz),
        "v_enu_m_s": None if msg.v_enu_m_s is None else list(msg.v_enu_m_s),
        "quality": msg.quality, "occluded": msg.occluded,
    }


def to_json(msg: PoseMessage) -> str:
    """One-line JSON form, for logs and debugging."""
    return json.dumps(to_dict(msg), separators=(",", ":"))


_JSON_REQUIRED = ("body", "t_capture_s", "p_enu_m", "q_wxyz")
_JSON_FIELDS = {"version", "body", "seq", "publisher_id", "t_capture_s", "t_receive_s",
                "p_enu_m", "q_wxyz", "v_enu_m_s", "quality", "occluded"}


def from_dict(d: dict[str, Any]) -> PoseMessage:
    """Inverse of :func:`to_dict`; raise :class:`MocapDecodeError` naming the bad field."""
    if not isinstance(d, dict):
        raise MocapDecodeError(f"expected a JSON object, got {type(d).__name__}")
    unknown = sorted(set(d) - _JSON_FIELDS)
    if unknown:
        raise MocapDecodeError(f"unknown field {unknown[0]!r}, expected some of "
                               + ", ".join(sorted(_JSON_FIELDS)))
    missing = [k for k in _JSON_REQUIRED if k not in d]
    if missing:
        raise MocapDecodeError(f"missing field {missing[0]!r}")
    try:
        v = d.get("v_enu_m_s")
        return PoseMessage(
            body=str(d["body"]), t_capture_s=float(d["t_capture_s"]),
            p_enu_m=_tuple(d["p_enu_m"], 3, "p_enu_m"), q_wxyz=_tuple(d["q_wxyz"], 4, "q_wxyz"),
            v_enu_m_s=None if v is None else _tuple(v, 3, "v_enu_m_s"),
            quality=float(d.get("quality", 1.0)), occluded=bool(d.get("occluded", False)),
            seq=int(d.get("seq", 0)), publisher_id=int(d.get("publisher_id", 0)),
            t_receive_s=None if d.get("t_receive_s") is None else float(d["t_receive_s"]),
            version=int(d.get("version", SCHEMA_VERSION)))
    except (TypeError, ValueError) as exc:
        raise MocapDecodeError(str(exc)) from None


def from_json(text: str | bytes) -> PoseMessage:
    """Parse the JSON form; raise :class:`MocapDecodeError` on bad JSON or bad fields."""
    try:
        d = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MocapDecodeError(f"not valid JSON: {exc}") from None
    return from_dict(d)


def _tuple(raw: Any, n: int, name: str) -> tuple[float, ...]:
    if not isinstance(raw, list | tuple) or len(raw) != n:
        raise ValueError(f"{name} {raw!r} must be a list of {n} numbers")
    return tuple(float(x) for x in raw)


# -------------------------------------------------------------------------- key expressions


@dataclass(frozen=True)
class KeyConfig:
    """Where poses live in the Zenoh key space: ``<prefix>/<body>/<suffix>``."""

    prefix: str = "aaal/mocap"
    suffix: str = "pose"

    def __post_init__(self) -> None:
        for name in ("prefix", "suffix"):
            value = getattr(self, name)
            if not value or value.startswith("/") or value.endswith("/") or \
                    set("*$?#").intersection(value):
                raise ValueError(f"{name} {value!r} must be a non-empty key expression without "
                                 "leading/trailing '/' or wildcards")

    def pose_key(self, body: str) -> str:
        """Key expression of one body's pose stream."""
        return f"{self.prefix}/{check_body_name(body)}/{self.suffix}"

    def all_poses_key(self) -> str:
        """Key expression matching every body's pose stream."""
        return f"{self.prefix}/*/{self.suffix}"

    def body_of(self, key: str) -> str:
        """Body name from a pose key; ``ValueError`` if ``key`` is not one of ours."""
        head, tail = self.prefix + "/", "/" + self.suffix
        if not (key.startswith(head) and key.endswith(tail)) or \
                len(key) <= len(head) + len(tail):
            raise ValueError(f"key {key!r} is not of the form {self.pose_key('<body>')!r}")
        return check_body_name(key[len(head):-len(tail)])


__all__ = [
    "SCHEMA_VERSION", "HEADER_SIZE", "KeyConfig", "MocapDecodeError",
    "PoseMessage", "check_body_name", "decode", "encode", "from_dict",
    "from_json", "to_dict", "to_json",
]
