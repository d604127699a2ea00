"""What the stub world publishes on Zenoh besides MAVLink: true poses in the ``mocap/`` format
and the follower camera's rendered frames, so the app's mocap and camera sources run unchanged.

Poses: each vehicle under its name (``follower``, ``carrier``) and, when there is a carrier,
its pad (``pad``: centre of the pad's top surface, level, with the carrier's heading), on
``aaal/mocap/<body>/pose`` through :class:`mocap.streams.zenoh_io.PosePublisher`. The mocap
imperfections
are configurable: rate, latency (a sample is published ``latency_s`` after its capture time),
position/attitude noise and random dropouts. Frames: :class:`sim_stub.camera_render.CameraRenderer`
from the true follower and pad poses, on ``aaal/camera/follower/image`` (``mocap.streams.image``).
Capture times are ``time.monotonic()`` seconds, the clock every process on the machine shares.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mocap.base.frames import quat_from_yaw, quat_multiply, quat_normalize
from mocap.base.tomlconf import bounds


@dataclass(frozen=True)
class PoseStreamConfig:
    """The simulated mocap system."""

    rate_hz: float = field(default=100.0, metadata=bounds(0.0, 1000.0))  # 0: off
    latency_s: float = field(default=0.005, metadata=bounds(0.0, 1.0))
    position_noise_m: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    attitude_noise_rad: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    dropout_prob: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    seed: int = 0


@dataclass(frozen=True)
class CameraStreamConfig:
    """The follower's camera stream; off unless a rate is given (rendering costs CPU)."""

    rate_hz: float = field(default=0.0, metadata=bounds(0.0, 120.0))
    name: str = "follower"
    # capture → publication: a real camera, its driver and the detector's queue deliver each
    # frame tens of ms after its exposure; the frame still carries its capture time
    latency_s: float = field(default=0.0, metadata=bounds(0.0, 0.5))


@dataclass(frozen=True)
class TruePose:
    """A body's true pose at capture time ``t_mono_s`` (ENU, FLU→ENU scalar-first)."""

    body: str
    t_mono_s: float
    p_enu_m: np.ndarray
    q_wxyz: np.ndarray
    v_enu_m_s: np.ndarray


class PoseSampler:
    """Turns true poses into mocap samples: rate, noise, dropouts, latency. Pure: time is given.

    :meth:`capture` is called every world tick; it takes a sample when one is due and queues it
    for release ``latency_s`` later; :meth:`release` returns the samples due by ``now``.
    """

    def __init__(self, cfg: PoseStreamConfig) -> None:
        self.cfg = cfg
        self._rng = np.random.default_rng(cfg.seed)
        self._next_s = -math.inf
        self._pending: deque[TruePose] = deque()
        self.dropped = 0
        self.captured = 0

    def capture(self, t_mono_s: float, poses: list[TruePose]) -> None:
        if self.cfg.rate_hz <= 0 or t_mono_s < self._next_s:
            return
        period = 1.0 / self.cfg.rate_hz
        self._next_s = max(self._next_s + period, t_mono_s) if math.isfinite(self._next_s) \
            else t_mono_s + period
        for pose in poses:
            if self._rng.random() < self.cfg.dropout_prob:
                self.dropped += 1
                continue
            self.captured += 1
            self._pending.append(self._noisy(pose))

    def _noisy(self, pose: TruePose) -> TruePose:
        p = pose.p_enu_m + self._rng.normal(0.0, self.cfg.position_noise_m, 3) \
            if self.cfg.position_noise_m > 0 else pose.p_enu_m
        q = pose.q_wxyz
        if self.cfg.attitude_noise_rad > 0:
            rv = self._rng.normal(0.0, self.cfg.attitude_noise_rad, 3)
            a = float(np.linalg.norm(rv))
            dq = np.array([1.0, 0.0, 0.0, 0.0]) if a < 1e-12 else np.concatenate(
                [[math.cos(a / 2)], math.sin(a / 2) * rv / a])
            q = quat_normalize(quat_multiply(q, dq))
        return TruePose(pose.body, pose.t_mono_s, np.asarray(p), np.asarray(q), pose.v_enu_m_s)

    def release(self, now_mono_s: float) -> list[TruePose]:
        out = []
        while self._pending and self._pending[0].t_mono_s + self.cfg.latency_s <= now_mono_s:
            out.append(self._pending.popleft())
        return out


def pad_pose(carrier_p_enu_m: np.ndarray, carrier_q_wxyz: np.ndarray, carrier_v: np.ndarray,
             pad_height_m: float, t_mono_s: float) -> TruePose:
    """The pad: ``pad_height_m`` above the carrier's origin, level, with the carrier's heading.

    The carrier tilts a little when it moves; the pad frame stays level here, as the stub's
    ground contact treats the pad as a level surface.
    """
    w, x, y, z = carrier_q_wxyz
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    p = np.asarray(carrier_p_enu_m, dtype=float) + np.array([0.0, 0.0, pad_height_m])
    return TruePose("pad", t_mono_s, p, quat_from_yaw(yaw), np.asarray(carrier_v, dtype=float))


class ZenohStreams:
    """Publishes the world's poses (and frames) on a Zenoh session the caller opened."""

    def __init__(self, session, bodies: list[str], poses: PoseStreamConfig,
                 camera: CameraStreamConfig | None = None, renderer=None) -> None:
        from mocap.streams.zenoh_io import PosePublisher  # zenoh only when the streams are used

        self._session = session
        self.sampler = PoseSampler(poses)
        self._pubs = {b: PosePublisher(session, b) for b in bodies}
        self.published = 0
        self.camera = camera or CameraStreamConfig()
        self._renderer = renderer
        self._img_pub = None
        self._next_frame_s = -math.inf
        self.frames = 0
        self._frames_due: deque[tuple[float, bytes]] = deque()  # (publish at, encoded frame)
        if self.camera.rate_hz > 0:
            from mocap.streams.image import image_key
            self._img_pub = session.declare_publisher(image_key(self.camera.name))

    def tick(self, now_mono_s: float, poses: list[TruePose]) -> None:
        self.sampler.capture(now_mono_s, poses)
        for s in self.sampler.release(now_mono_s):
            pub = self._pubs.get(s.body)
            if pub is not None:
                pub.publish(s.t_mono_s, s.p_enu_m, s.q_wxyz, s.v_enu_m_s)
                self.published += 1
        if self._img_pub is not None and now_mono_s >= self._next_frame_s:
            self._next_frame_s = max(self._next_frame_s + 1.0 / self.camera.rate_hz,
                                     now_mono_s) if math.isfinite(self._next_frame_s) \
                else now_mono_s + 1.0 / self.camera.rate_hz
            self._frame(now_mono_s, poses)
        while self._frames_due and self._frames_due[0][0] <= now_mono_s:
            self._img_pub.put(self._frames_due.popleft()[1])

    def _frame(self, now_mono_s: float, poses: list[TruePose]) -> None:
        by = {p.body: p for p in poses}
        if "follower" not in by or "pad" not in by:
            return
        from mocap.streams.image import ImageMessage, encode_image

        if self._renderer is None:
            from sim_stub.camera_render import CameraRenderer
            self._renderer = CameraRenderer()
        f, pad = by["follower"], by["pad"]
        # stamped with the poses' time (the last physics step), not the loop's wake-up: the
        # app places the pad with the follower's attitude at this stamp
        frame = self._renderer.render(f.t_mono_s, f.p_enu_m, f.q_wxyz, pad.p_enu_m, pad.q_wxyz)
        self._frames_due.append((frame.t_capture_s + self.camera.latency_s,
                                 encode_image(ImageMessage(frame.t_capture_s, self.frames,
                                                           frame.image))))
        self.frames += 1

    def close(self) -> None:
        for pub in self._pubs.values():
            pub.close()
        if self._img_pub is not None:
            self._img_pub.undeclare()
