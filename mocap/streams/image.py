"""Camera frames over Zenoh: one versioned binary message per image, with its capture time.

The stub world publishes the follower camera's rendered frames with it; the app's camera
source reads them exactly as it would read a real camera through a bridge. Layout
(little-endian): magic ``b"AAIM"``, version u8, encoding u8 (0 mono8, 1 bgr8), reserved u16,
sequence u32, width u16, height u16, capture time f64 (s, the publisher's monotonic clock),
then the pixel rows. Key: ``aaal/camera/<name>/image``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

MAGIC = b"AAIM"
VERSION = 1
_HEADER = struct.Struct("<4sBBHIHHd")
ENCODINGS = {0: ("mono8", 1), 1: ("bgr8", 3)}


def image_key(camera: str = "follower", prefix: str = "aaal/camera") -> str:
    return f"{prefix}/{camera}/image"


class ImageDecodeError(ValueError):
    """A payload that is not a valid image message."""


@dataclass(frozen=True)
class ImageMessage:
    t_capture_s: float
    seq: int
    image: np.ndarray  # (h, w) uint8 or (h, w, 3) uint8 BGR


def encode_image(msg: ImageMessage) -> bytes:
    img = np.ascontiguousarray(msg.image, dtype=np.uint8)
    if img.ndim == 2:
        enc = 0
    elif img.ndim == 3 and img.shape[2] == 3:
        enc = 1
    else:
        raise ValueError(f"image must be (h, w) or (h, w, 3) uint8, got shape {img.shape}")
    h, w = img.shape[:2]
    return _HEADER.pack(MAGIC, VERSION, enc, 0, msg.seq & 0xFFFFFFFF, w, h,
                        float(msg.t_capture_s)) + img.tobytes()


def decode_image(payload: bytes | bytearray | memoryview) -> ImageMessage:
    buf = bytes(payload)
    if len(buf) < _HEADER.size:
        raise ImageDecodeError(f"image message too short: {len(buf)} bytes")
    magic, version, enc, _, seq, w, h, t = _HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise ImageDecodeError(f"not an image message (magic {magic!r})")
    if version != VERSION:
        raise ImageDecodeError(f"image message version {version}, expected {VERSION}")
    if enc not in ENCODINGS:
        raise ImageDecodeError(f"unknown image encoding {enc}")
    channels = ENCODINGS[enc][1]
    n = w * h * channels
    if len(buf) - _HEADER.size != n:
        raise ImageDecodeError(f"image payload {len(buf) - _HEADER.size} bytes, expected {n} "
                               f"for {w}x{h}x{channels}")
    shape = (h, w) if channels == 1 else (h, w, channels)
    img = np.frombuffer(buf, dtype=np.uint8, offset=_HEADER.size).reshape(shape)
    return ImageMessage(t_capture_s=t, seq=seq, image=img)
