"""Camera frames of a flight log detected again, for ``aaal replay --set camera.…``.

A changed detector (pad layout, intrinsics, calibration file) sees the logged frames anew: each
``/camera/image`` JPEG is decoded and given to :class:`~aaal_flight.vision.detector.PadDetector`
built from the changed ``[camera]``; a detection becomes a carrier measurement the way
:class:`~aaal_flight.edges.pose_sources.CameraSource` makes one (the pad in the body frame
rotated by the follower's attitude at the capture time, eq. of ``vision/world.py``).

What is not the flight's own: the follower's state at a frame comes from the logged tick
inputs (100 Hz, interpolated by :class:`~aaal_flight.edges.state_history.StateHistory`),
not from the attitude stream the app had (50–250 Hz); the frames went through JPEG once more;
and a measurement is handed to the estimator at its capture time plus the median hand-over
delay of the flight's own camera measurements. So a re-detected replay is close to, not bit
for bit, what the flight would have done.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass

import numpy as np

from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.edges.state_history import StateHistory


@dataclass(frozen=True)
class Redetected:
    t_now_s: float  # when it is handed to the estimator in the replay
    meas: TargetMeasurement


def wants_redetect(overrides: list[str]) -> bool:
    """Whether ``--set`` changes what the camera source would have measured."""
    return any(o.split("=", 1)[0].strip().startswith("camera.") for o in overrides)


def redetect(frames: list[dict], ticks: list[FollowerState], camera_cfg,
             handover_delay_s: float) -> list[Redetected]:
    """Detect the pad again in ``frames`` (``/camera/image`` messages) with ``camera_cfg`` (a
    ``CameraSourceConfig``), the follower's state from ``ticks``."""
    import cv2

    from aaal_flight.vision.calibration import read_calibration
    from aaal_flight.vision.detector import PadDetector
    from aaal_flight.vision.world import pad_position_world
    from mocap.base.frames import quat_normalize
    camera = camera_cfg.camera
    if camera_cfg.calibration_file:
        camera = read_calibration(camera_cfg.calibration_file).apply_to(camera)
    detector = PadDetector(camera=camera, layout=camera_cfg.layout)
    history = StateHistory(span_s=1e9)  # the whole flight: frames are looked up out of order
    for f in ticks:
        history.add(FollowerState(f.t_s, f.p_enu_m, f.v_enu_m_s, quat_normalize(f.q_wxyz)))
    out: list[Redetected] = []
    for fr in frames:
        t_img = fr["timestamp"]["sec"] + fr["timestamp"]["nsec"] * 1e-9
        img = cv2.imdecode(np.frombuffer(base64.b64decode(fr["data"]), np.uint8),
                           cv2.IMREAD_COLOR)
        state = history.at(t_img)
        if img is None or state is None:
            continue
        if img.shape[:2] != (camera.height_px, camera.width_px):
            continue  # not what the intrinsics are for (the flight refused these too)
        det = detector.detect(img, t_img, state.q_wxyz)
        if det is None:
            continue
        p = pad_position_world(state.p_enu_m, state.q_wxyz, det.p_pad_body_m)
        out.append(Redetected(t_img + handover_delay_s, TargetMeasurement(t_img, p)))
    return out
