"""Camera frames of a flight log detected again, for ``aaal replay --set camera.…``.

A changed detector (pad layout, intrinsics, calibration file) sees the logged frames anew: each
``/camera/image`` frame is decoded and given to :class:`~aaal_flight.vision.detector.PadDetector`
built from the changed ``[camera]``; a detection becomes a carrier measurement the way
:class:`~aaal_flight.edges.pose_sources.CameraSource` makes one (the pad in the body frame
rotated by the follower's attitude at the capture time, eq. of ``vision/world.py``).

Two ways, by what the log holds:

* :class:`Redetector` — a log with ``/camera/detection`` (each frame the flight's detector
  processed, in order, with the attitude it was given, the follower state that placed its
  detection and when it was done). The same frames go through the new detector in the same
  order (the detector keeps state from frame to frame), with the same inputs, and each
  detection is handed over where the flight handed over its own (or, found only now, where the
  flight finished that frame). With frames kept losslessly (``log.camera_format = "png"``)
  and every frame kept (``camera_frame_every = 1``), an unchanged detector gives back the
  flight's measurements bit for bit; JPEG frames (``lossy``) or thinned ones (``missing``:
  the flight's own detection is kept for them) are counted, and make it close, not exact.
  Frames before the first tick are covered like any other.
* :func:`redetect` — an older log without ``/camera/detection``: the frames from the first
  tick on, the follower's state from the 100 Hz tick inputs (not the attitude stream the app
  had), each detection handed over at its capture time plus the flight's median hand-over
  delay; the detections before the first tick stay the flight's own. Close to, not bit for
  bit, the flight.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from typing import Any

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


def _decode(fr: dict[str, Any]) -> np.ndarray | None:
    """The frame's pixels as the flight had them (PNG: exactly; JPEG: once more through it).
    ``IMREAD_UNCHANGED``: a grey frame stays grey, as the detector got it."""
    import cv2
    try:
        buf = np.frombuffer(base64.b64decode(fr["data"], validate=True), np.uint8)
    except (KeyError, TypeError, ValueError):
        return None
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None


class Redetector:
    """The flight's processed frames through a changed detector, in the flight's order.

    Feed it the log's ``/camera/image`` (:meth:`frame`) and ``/camera/detection``
    (:meth:`record`) messages in file order; a frame is always logged before its record."""

    def __init__(self, camera_cfg: Any) -> None:
        from aaal_flight.vision.calibration import read_calibration
        from aaal_flight.vision.detector import PadDetector
        camera = camera_cfg.camera
        if camera_cfg.calibration_file:
            camera = read_calibration(camera_cfg.calibration_file).apply_to(camera)
        self.cfg = camera_cfg
        self.detector = PadDetector(camera=camera, layout=camera_cfg.layout)
        self._fitted = camera_cfg.frames != "device"  # a device's frames fit it at start
        self._frames: dict[int, list[tuple[float, dict]]] = {}
        self.processed = 0
        self.missing = 0  # records whose frame the log does not hold (thinned, lost)
        self.lossy = 0  # frames re-detected from JPEG: not the flight's pixels
        self.refused = 0  # undecodable frames, or of another size than the intrinsics

    def frame(self, fr: dict[str, Any]) -> None:
        try:
            seq = int(fr["seq"])
            t = float(fr["timestamp"]["sec"]) + float(fr["timestamp"]["nsec"]) * 1e-9
        except (KeyError, TypeError, ValueError):
            self.refused += 1
            return
        self._frames.setdefault(seq, []).append((t, fr))
        if len(self._frames) > 256:  # frames the flight never processed (the slot dropped)
            for k in sorted(self._frames)[:128]:
                del self._frames[k]

    def _take(self, seq: int, t_capture_s: float) -> dict | None:
        cands = self._frames.get(seq, [])
        for i, (t, fr) in enumerate(cands):
            if abs(t - t_capture_s) < 1e-6:  # the image's stamp is the capture time in ns
                del cands[i]
                if not cands:
                    del self._frames[seq]
                return fr
        return None

    def record(self, rec: dict[str, Any]) -> tuple[str, TargetMeasurement | None]:
        """Detect the frame of one ``/camera/detection`` record again: ``("missing", None)``
        when the log lacks it (keep the flight's own), else ``("done", measurement or
        None)``."""
        from aaal_flight.vision.capture import CaptureError, fit_camera_to_frame
        from aaal_flight.vision.world import pad_position_world
        try:  # the exact float the flight used (not the image's ns stamp), and its inputs
            t_img, seq = float(rec["t_capture_s"]), int(rec["seq"])
            q_hint = _vec_or_none(rec.get("q_hint_wxyz"))
            st = rec.get("state")
            p_f = None if st is None else _vec_or_none(st["p_enu_m"])
            q_f = None if st is None else _vec_or_none(st["q_wxyz"])
        except (KeyError, TypeError, ValueError):  # a record that is not one: refused
            self.refused += 1
            return "missing", None
        fr = self._take(seq, t_img)
        img = None if fr is None else _decode(fr)
        if fr is None or img is None:
            self.missing += fr is None
            self.refused += fr is not None
            return "missing", None
        self.lossy += fr.get("format") != "png"
        cam = self.detector.camera
        if not self._fitted:
            try:
                cam, _ = fit_camera_to_frame(cam, img.shape[1], img.shape[0])
            except CaptureError:
                self.refused += 1
                return "missing", None
            self.detector = type(self.detector)(camera=cam, layout=self.cfg.layout)
            self._fitted = True
        if img.shape[:2] != (cam.height_px, cam.width_px):
            self.refused += 1
            return "missing", None
        det = self.detector.detect(img, t_img, q_hint)
        self.processed += 1
        if det is None or p_f is None or q_f is None:
            return "done", None
        return "done", TargetMeasurement(t_img, pad_position_world(p_f, q_f, det.p_pad_body_m))


def _vec_or_none(v: Any) -> np.ndarray | None:
    return None if v is None else np.array([float(x) for x in v])
