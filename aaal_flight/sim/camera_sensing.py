"""Camera sensing: vision in the loop with the app's own ArUco detector.

At ``sensing.rate_hz`` the follower camera's view of the pad is rendered from the true poses
(:class:`sim_stub.camera_render.CameraRenderer`: pinhole intrinsics, 640×480 by default, its
field of view; sensor noise; motion blur from the image motion of the pad during the
exposure), then :class:`aaal_flight.vision.detector.PadDetector` — the same code the flight
app's camera source runs — finds the markers and the pad pose in the body frame, and the
measurement is the pad in the world frame, ``p_follower(t_img) + R(t_img) p_pad_body``
(:func:`aaal_flight.vision.world.pad_position_world`, with the follower's own pose at the image
time as the app has it from PX4). It arrives ``sensing.latency_s`` after the image (processing
latency). When the pad is out of view or not detected, nothing arrives.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.sim.scenario import ScenarioConfig
from aaal_flight.sim.sensing import DelayLine, _Clock
from aaal_flight.vision.detector import PadDetector
from aaal_flight.vision.world import pad_position_world
from mocap.base.frames import quat_from_yaw, quat_to_rotmat
from mocap.scene.pad import CameraModel, PadLayout
from sim_stub.camera_render import CameraRenderer, RenderEffects, camera_pose_world
from sim_stub.carrier import CarrierSample
from sim_stub.quadrotor import QuadrotorState

_BLUR_MAX_PX = 40.0


class _NoiseBank:
    """Gaussian grey-level noise (σ in grey levels), as saturating add/subtract planes."""

    _PAD_PX = 64

    def __init__(self, width_px: int, height_px: int, sigma_grey: float,
                 rng: np.random.Generator) -> None:
        self._rng = rng
        self._h, self._w = height_px, width_px
        self.sigma_grey = sigma_grey
        if sigma_grey > 0.0:
            n = rng.normal(0.0, sigma_grey, (height_px + self._PAD_PX, width_px + self._PAD_PX))
            n = np.rint(n)
            self._pos = np.clip(n, 0, 255).astype(np.uint8)
            self._neg = np.clip(-n, 0, 255).astype(np.uint8)

    def apply(self, img: np.ndarray) -> np.ndarray:
        if self.sigma_grey <= 0.0:
            return img
        dy, dx = (int(v) for v in self._rng.integers(0, self._PAD_PX, 2))
        pos = np.ascontiguousarray(self._pos[dy:dy + self._h, dx:dx + self._w])
        neg = np.ascontiguousarray(self._neg[dy:dy + self._h, dx:dx + self._w])
        return cv2.subtract(cv2.add(img, pos), neg)


class CameraSensing:
    """Rendered frames through the app's detector; counts frames and detections."""

    def __init__(self, scn: ScenarioConfig, rng: np.random.Generator) -> None:
        cfg = scn.sensing
        cam = cfg.camera
        self._cfg = cam
        self._clock = _Clock(cfg.rate_hz)
        self._line = DelayLine(cfg.latency_s)
        # Sensor noise is added here, not by the renderer: drawing 300k normals per frame costs
        # more than rendering and detecting together; windows of a pre-drawn bank at random
        # offsets give the same per-pixel statistics at a fraction of the cost.
        self._effects = RenderEffects()
        self._noise = _NoiseBank(cam.model.width_px, cam.model.height_px,
                                 cam.noise_sigma_grey, rng)
        self.renderer = CameraRenderer(cam.model, cam.layout, self._effects, rng)
        self.detector = PadDetector(cam.model, cam.layout, cam.detector)
        self._corners = pad_corners_m(cam.layout)
        self.frames = 0
        self.detections = 0
        self.errors_m: list[float] = []  # ‖measured − true pad position‖ per detection
        self.t_last_frame_s: float | None = None  # for the supervisor's camera watchdog
        self.t_last_detection_s: float | None = None  # ... and its marker watchdog

    @property
    def next_event_s(self) -> float:
        return min(self._clock.next_s, self._line.next_arrival_s)

    def _blur(self, follower: QuadrotorState, carrier: CarrierSample) -> tuple[float, float]:
        """Length (px) and angle of the pad centre's image motion during the exposure."""
        model = self._cfg.model
        p_wc, r_wc = camera_pose_world(model, follower.p_enu_m, follower.q_wxyz)
        p = r_wc.T @ (carrier.p_enu_m - p_wc)
        if p[2] <= 1e-3:
            return 0.0, 0.0
        # d/dt of the pad in the camera frame: relative velocity minus the camera's rotation
        omega_cam = model.r_body_cam.T @ follower.omega_flu_rad_s
        pd = r_wc.T @ (carrier.v_enu_m_s - follower.v_enu_m_s) - np.cross(omega_cam, p)
        ud = model.fx_px * (pd[0] / p[2] - p[0] * pd[2] / p[2] ** 2)
        vd = model.fy_px * (pd[1] / p[2] - p[1] * pd[2] / p[2] ** 2)
        # beyond a few tens of pixels no marker survives anyway; the cap bounds the kernel
        length = min(math.hypot(ud, vd) * self._cfg.exposure_s, _BLUR_MAX_PX)
        return length, math.atan2(vd, ud)

    def poll(self, t_s: float, follower: QuadrotorState, carrier: CarrierSample
             ) -> list[TargetMeasurement]:
        if self._clock.due(t_s):
            self.frames += 1
            self.t_last_frame_s = t_s
            if not pad_in_view(self._cfg.model, self._corners, follower, carrier):
                # nothing of the pad in the image: no need to render an empty frame
                return self._line.pop_arrived(t_s)
            effects = self._effects
            if self._cfg.blur:
                length, angle = self._blur(follower, carrier)
                effects = RenderEffects(blur_length_px=length, blur_angle_rad=angle)
            frame = self.renderer.render(t_s, follower.p_enu_m, follower.q_wxyz,
                                         carrier.p_enu_m, quat_from_yaw(carrier.yaw_rad),
                                         effects)
            det = self.detector.detect(self._noise.apply(frame.image), t_s, follower.q_wxyz)
            if det is not None:
                self.detections += 1
                self.t_last_detection_s = t_s
                p = pad_position_world(follower.p_enu_m, follower.q_wxyz, det.p_pad_body_m)
                self.errors_m.append(float(np.linalg.norm(p - carrier.p_enu_m)))
                self._line.push(TargetMeasurement(t_s, p))
        return self._line.pop_arrived(t_s)


def pad_corners_m(layout: PadLayout) -> np.ndarray:
    """(4, 3) corners of the printed pad in the pad frame (z up, origin the landing point)."""
    x0, x1, y0, y1 = layout.extent_m()
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def pad_in_view(model: CameraModel, corners_pad_m: np.ndarray, follower: QuadrotorState,
                carrier: CarrierSample) -> bool:
    """Whether any part of the printed pad can be in the image (a conservative test: the
    pad's bounding box in the image overlaps the image, all its corners in front)."""
    p_wc, r_wc = camera_pose_world(model, follower.p_enu_m, follower.q_wxyz)
    r_wp = quat_to_rotmat(quat_from_yaw(carrier.yaw_rad))
    pts = (corners_pad_m @ r_wp.T + carrier.p_enu_m - p_wc) @ r_wc  # rows: camera frame
    if np.any(pts[:, 2] <= 0.02):
        return False
    u = model.fx_px * pts[:, 0] / pts[:, 2] + model.cx_px
    v = model.fy_px * pts[:, 1] / pts[:, 2] + model.cy_px
    return bool(u.max() >= 0.0 and u.min() < model.width_px
                and v.max() >= 0.0 and v.min() < model.height_px)

