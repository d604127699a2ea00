"""The message schemas of the flight log (JSON encoding, so no protobuf is needed to read it).

Where Foxglove has a well-known schema it is used under its own name, so Foxglove's 3D, Image
and Log panels understand the channel as it is (docs.foxglove.dev, "Message schemas":
``foxglove.PoseInFrame``, ``foxglove.FrameTransform``, ``foxglove.CompressedImage``,
``foxglove.Log``). The JSON form of their ``bytes`` fields is base64 (``contentEncoding``).
aaal's own records (the tick row, events, raw mocap samples, the PX4 clock offset) are JSON
objects under ``aaal.*`` names; PlotJuggler's MCAP loader plots their numeric fields.

Frames: aaal works in world ENU, so the Foxglove frames are ``world`` (ENU) and the bodies'
FLU frames; quaternions go from aaal's ``(w, x, y, z)`` to Foxglove's ``{x, y, z, w}``.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from typing import Any

WORLD_FRAME = "world"  # ENU, the arena frame

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "pose": {"type": "object",
                                "properties": {"position": _VEC3, "orientation": _QUAT}}}},
    "foxglove.FrameTransform": {
        "title": "foxglove.FrameTransform", "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": _VEC3,
                       "rotation": _QUAT}},
    "foxglove.CompressedImage": {
        "title": "foxglove.CompressedImage", "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "data": {"type": "string", "contentEncoding": "base64"},
                       "format": {"type": "string"}}},
    "foxglove.Log": {
        "title": "foxglove.Log", "type": "object",
        "properties": {"timestamp": _TIME, "level": {"type": "integer"},
                       "message": {"type": "string"}, "name": {"type": "string"},
                       "file": {"type": "string"}, "line": {"type": "integer"}}},
    # aaal's own: free-form objects whose keys the docs (docs/flight-log.md) list per topic
    "aaal.Tick": {"title": "aaal.Tick", "type": "object"},
    "aaal.Event": {"title": "aaal.Event", "type": "object"},
    "aaal.MocapSample": {"title": "aaal.MocapSample", "type": "object"},
    "aaal.VehicleClock": {"title": "aaal.VehicleClock", "type": "object"},
    "aaal.Record": {"title": "aaal.Record", "type": "object"},
    # what aaal replay feeds the closed loop (aaal_flight/log/replay.py)
    "aaal.TickInput": {"title": "aaal.TickInput", "type": "object"},
    "aaal.Measurement": {"title": "aaal.Measurement", "type": "object"},
    "aaal.Prestream": {"title": "aaal.Prestream", "type": "object"},
    # each frame the camera source's detector processed, with the state it was given
    "aaal.CameraDetection": {"title": "aaal.CameraDetection", "type": "object"},
}

# foxglove.Log levels
LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4


def stamp(t_s: float) -> dict[str, int]:
    """A Foxglove time from seconds of the app's monotonic clock."""
    ns = max(0, int(round(t_s * 1e9)))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def stamp_s(ts: dict[str, int]) -> float:
    return ts["sec"] + ts["nsec"] * 1e-9


def _quat(q_wxyz: Sequence[float]) -> dict[str, float]:
    return {"x": float(q_wxyz[1]), "y": float(q_wxyz[2]), "z": float(q_wxyz[3]),
            "w": float(q_wxyz[0])}


def _vec(p: Sequence[float]) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def pose_in_frame(t_s: float, p_enu_m: Sequence[float], q_wxyz: Sequence[float],
                  frame_id: str = WORLD_FRAME) -> dict[str, Any]:
    return {"timestamp": stamp(t_s), "frame_id": frame_id,
            "pose": {"position": _vec(p_enu_m), "orientation": _quat(q_wxyz)}}


def frame_transform(t_s: float, child: str, p_enu_m: Sequence[float],
                    q_wxyz: Sequence[float], parent: str = WORLD_FRAME) -> dict[str, Any]:
    return {"timestamp": stamp(t_s), "parent_frame_id": parent, "child_frame_id": child,
            "translation": _vec(p_enu_m), "rotation": _quat(q_wxyz)}


def compressed_image(t_capture_s: float, data: bytes, frame_id: str = "camera",
                     fmt: str = "jpeg") -> dict[str, Any]:
    """``fmt``: ``"jpeg"`` or ``"png"`` (the two Foxglove's CompressedImage names)."""
    return {"timestamp": stamp(t_capture_s), "frame_id": frame_id,
            "data": base64.b64encode(data).decode("ascii"), "format": fmt}


def log_entry(t_s: float, kind: str, text: str, level: int = LOG_INFO) -> dict[str, Any]:
    return {"timestamp": stamp(t_s), "level": level, "message": text, "name": kind,
            "file": "", "line": 0}


def mocap_sample(m: Any) -> dict[str, Any]:
    """An ``aaal.MocapSample`` from a :class:`mocap.streams.schema.PoseMessage` (NaN/inf are
    for the caller's ``jsonable`` to clean)."""
    return {"body": m.body, "t_capture_s": m.t_capture_s, "t_receive_s": m.t_receive_s,
            "p_enu_m": list(m.p_enu_m), "q_wxyz": list(m.q_wxyz),
            "v_enu_m_s": None if m.v_enu_m_s is None else list(m.v_enu_m_s),
            "quality": m.quality, "occluded": m.occluded, "seq": m.seq,
            "publisher_id": m.publisher_id}
