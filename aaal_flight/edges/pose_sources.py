"""Pose sources: where the carrier measurements come from (one interface, two kinds).

* :class:`MocapSource` (cooperative arena): the carrier's rigid body over Zenoh in the ``mocap/``
  schema, in the mocap (arena) frame, which is PX4's local frame when PX4 fuses the follower's
  own mocap pose (EKF2 external vision, ``aaal_flight.edges.external_vision``). The carrier's
  pose is used as it is (absolute), not relative to the follower's mocap pose and added to PX4's
  follower position: in that relative form any mismatch between the PX4 telemetry and mocap
  time bases enters the carrier estimate as ``v_f · δt``, feedback of the follower's own motion
  (docs/design-notes.md, "Time").
* :class:`CameraSource` (non-cooperative): frames from an OpenCV capture device/URL or from a
  Zenoh image key (the stub world), the ArUco pad detector of ``aaal_flight.vision``, and the
  follower's attitude *at the image time* to rotate the body-frame pad position into ENU.

Both produce :class:`~aaal_flight.core.types.TargetMeasurement` with the capture time, and
expose the times the supervisor's watchdogs need (last pose, last frame, last marker).
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.edges.state_history import StateHistory
from aaal_flight.loop.messages import SourceStatus
from aaal_flight.vision.capture import (
    CaptureConfig,
    CaptureError,
    CaptureInfo,
    FrameGrabber,
    fit_camera_to_frame,
    make_grabber,
)
from aaal_flight.vision.latest import LatestSlot
from aaal_flight.vision.world import pad_position_world
from mocap.base.frames import quat_to_rotmat
from mocap.base.tomlconf import bounds
from mocap.scene.pad import CameraModel, PadLayout
from mocap.streams.image import ImageDecodeError, decode_image, image_key
from mocap.streams.ingest import PlausibilityConfig
from mocap.streams.zenoh_io import ZenohConfig


class PoseSourceError(RuntimeError):
    """A pose source could not start (no device, no publisher, bad calibration...)."""


class PoseSource(Protocol):
    async def start(self) -> None: ...

    async def stop(self) -> None: ...

    def drain(self) -> list[TargetMeasurement]:
        """New carrier measurements since the last call, oldest first."""
        ...

    def status(self) -> SourceStatus:
        """Watchdog inputs (``t_pose_s``, ``t_camera_s``, ``t_marker_s``) and counters."""
        ...


@dataclass(frozen=True)
class MocapStatus(SourceStatus):
    """The mocap source's status: the carrier's stream counters on top of the pose time."""

    mocap_malformed: int = 0  # undecodable payloads on the stream
    mocap_rejected: int = 0  # carrier samples refused by the plausibility checks
    mocap_multiple_publishers: bool = False
    # interference on the carrier's key (second publisher, a copied id, jumps), or None
    mocap_suspect: str | None = None
    mocap_future: int = 0  # carrier samples stamped too far in the future

    def suspect(self) -> str | None:
        return self.mocap_suspect


@dataclass(frozen=True)
class CameraStatus(SourceStatus):
    """The camera source's status: frame and detection counters on top of the times."""

    frames_processed: int = 0
    frames_detected: int = 0
    frames_skipped: int = 0
    frames_malformed: int = 0
    frames_dropped: int = 0
    frames_state_held: int = 0  # detections placed with a held (not interpolated) attitude
    history_rejected: int = 0  # follower-state samples the history refused
    frames_wrong_size: int = 0
    # a capture device's counters (None: frames from Zenoh, no device)
    capture_read_failures: int | None = None
    capture_dropped: int | None = None
    capture_late: int | None = None
    capture_stamps_refused: int | None = None


# ---------------------------------------------------------------------------------- mocap
@dataclass(frozen=True)
class MocapSourceConfig:
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    carrier_body: str = "carrier"
    # the landing point in the carrier body's frame (m): the pad's top above its origin
    pad_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.1)
    plausibility: PlausibilityConfig = field(default_factory=PlausibilityConfig)
    wait_publisher_s: float = field(default=5.0, metadata=bounds(0.0, 60.0))


class MocapSource:
    def __init__(self, cfg: MocapSourceConfig, history: StateHistory,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.history = history
        self.clock = clock
        self._session = None
        self._sub = None
        self._clock_server = None
        self._queue: asyncio.Queue | None = None
        self.t_pose_s: float | None = None
        self.recorder = None  # the flight log: every raw sample is kept (aaal replay)
        self._extra_subs: list = []  # subscribe_body's: the log's, never the measurements'

    async def start(self) -> None:
        from mocap.streams.clock_sync import ClockServer
        from mocap.streams.zenoh_io import checked_subscriber, open_session
        try:
            self._session = await asyncio.to_thread(open_session, self.cfg.zenoh)
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own error types
            raise PoseSourceError(f"mocap: cannot open the Zenoh session: {exc}") from None
        # Bridges on other computers ([clock] mode = "sync") re-base onto this clock.
        self._clock_server = ClockServer(self._session, self.cfg.zenoh.keys, clock=self.clock)
        self._sub = checked_subscriber(self._session, keys=self.cfg.zenoh.keys,
                                       bodies=[self.cfg.carrier_body], clock=self.clock,
                                       cfg=self.cfg.plausibility)
        self._queue = self._sub.queue(maxsize=256)
        t0 = self.clock()
        body = self.cfg.carrier_body
        while self._sub.latest(body) is None:
            if self.clock() - t0 > self.cfg.wait_publisher_s:
                await self.stop()
                raise PoseSourceError(
                    f"mocap: no pose of {body!r} on {self.cfg.zenoh.keys.pose_key(body)} within "
                    f"{self.cfg.wait_publisher_s:g} s (is the mocap bridge running?)")
            await asyncio.sleep(0.02)

    def subscribe_body(self, body: str):
        """Another body on this source's session, with the carrier's ingest checks (its own
        subscriber, counters and queue: nothing of it reaches :meth:`drain`). For the flight
        log's copy of the follower's own pose (:mod:`aaal_flight.log.own_pose`)."""
        from mocap.streams.zenoh_io import checked_subscriber
        if self._session is None:
            raise PoseSourceError("mocap: subscribe_body before start")
        sub = checked_subscriber(self._session, keys=self.cfg.zenoh.keys, bodies=[body],
                                 clock=self.clock, cfg=self.cfg.plausibility)
        self._extra_subs.append(sub)
        return sub

    async def stop(self) -> None:
        for obj in (*self._extra_subs, self._sub, self._clock_server, self._session):
            if obj is not None:
                with contextlib.suppress(Exception):
                    obj.close()
        self._sub = self._clock_server = self._session = None
        self._extra_subs = []

    def drain(self) -> list[TargetMeasurement]:
        out: list[TargetMeasurement] = []
        if self._queue is None:
            return out
        offset = np.array(self.cfg.pad_offset_body_m)
        while not self._queue.empty():
            msg = self._queue.get_nowait()
            if self.recorder is not None:
                self.recorder.mocap_sample(msg)
            if msg.occluded or msg.body != self.cfg.carrier_body:
                continue
            pad = np.array(msg.p_enu_m) + quat_to_rotmat(np.array(msg.q_wxyz)) @ offset
            t = msg.t_capture_s
            self.t_pose_s = t
            out.append(TargetMeasurement(t_meas_s=t, p_enu_m=pad))
        return out

    def status(self) -> MocapStatus:
        sub, body = self._sub, self.cfg.carrier_body
        if sub is None:
            return MocapStatus(t_pose_s=self.t_pose_s)
        bc = sub.body_counters(body)
        return MocapStatus(t_pose_s=self.t_pose_s, mocap_malformed=sub.counters().malformed,
                           mocap_rejected=bc.rejected,
                           mocap_multiple_publishers=sub.multiple_publishers(body),
                           mocap_suspect=sub.suspect(body), mocap_future=bc.future)


# ---------------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class CameraSourceConfig:
    # "zenoh": frames from the stub world (or a camera bridge) on a Zenoh key;
    # "device": a camera on this computer, opened as [camera.capture] says
    frames: Literal["zenoh", "device"] = "zenoh"
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    camera_name: str = "follower"
    # OpenCV or ROS camera_info YAML; empty: the default camera model's intrinsics
    calibration_file: str = ""
    camera: CameraModel = field(default_factory=CameraModel)
    layout: PadLayout = field(default_factory=PadLayout)
    wait_first_frame_s: float = field(default=5.0, metadata=bounds(0.0, 60.0))
    # How long after its capture time a detection may wait for the follower attitude sample
    # that follows it, so the attitude is interpolated there rather than held from up to one
    # attitude period before (docs/flight-app.md "Camera timing"); 0: use what has arrived.
    state_wait_s: float = field(default=0.03, metadata=bounds(0.0, 0.2))


class CameraSource:
    def __init__(self, cfg: CameraSourceConfig, history: StateHistory,
                 clock: Callable[[], float] = time.monotonic) -> None:
        from aaal_flight.vision.calibration import read_calibration
        from aaal_flight.vision.detector import PadDetector
        self.cfg = cfg
        self.history = history
        self.clock = clock
        camera = cfg.camera
        if cfg.calibration_file:
            camera = read_calibration(cfg.calibration_file).apply_to(camera)  # clear errors
        self.detector = PadDetector(camera=camera, layout=cfg.layout)
        # the newest frame only: a slow detector never works through a backlog
        self._frames: LatestSlot[tuple[float, int, np.ndarray]] = LatestSlot()
        self.recorder = None  # the flight log: every captured frame is kept (aaal replay)
        self.frames_malformed = 0
        self._out: list[TargetMeasurement] = []
        self._task: asyncio.Task | None = None
        self._closers: list[Callable[[], None]] = []
        self.t_camera_s: float | None = None
        self.t_marker_s: float | None = None
        self.processed = 0
        self.detected = 0
        self.skipped = 0
        self.no_state = 0
        self.state_held = 0  # detections placed with a held attitude (the wait ran out)
        self.wrong_size = 0  # frames of another size than the calibration's: refused
        self._last_seq: int | None = None
        self._grabber: FrameGrabber | None = None
        self.capture_info: CaptureInfo | None = None
        self.notes: list[str] = []  # what the start decided (scaled intrinsics …), for the log

    async def start(self) -> None:
        if self.cfg.frames == "zenoh":
            await self._start_zenoh()
        else:
            await self._start_device()
        t0 = self.clock()
        while self._frames.received == 0:
            if self.clock() - t0 > self.cfg.wait_first_frame_s:
                await self.stop()
                where = (image_key(self.cfg.camera_name) if self.cfg.frames == "zenoh"
                         else f"device {self.cfg.device!r}")
                raise PoseSourceError(f"camera: no frame from {where} within "
                                      f"{self.cfg.wait_first_frame_s:g} s")
            await asyncio.sleep(0.01)
        self._task = asyncio.create_task(self._run(), name="camera-detector")

    async def _start_zenoh(self) -> None:
        from mocap.streams.zenoh_io import open_session
        try:
            session = await asyncio.to_thread(open_session, self.cfg.zenoh)
        except Exception as exc:  # noqa: BLE001
            raise PoseSourceError(f"camera: cannot open the Zenoh session: {exc}") from None

        def on_sample(sample) -> None:  # Zenoh thread
            try:
                msg = decode_image(sample.payload.to_bytes())
            except ImageDecodeError:
                self.frames_malformed += 1
                return
            self._frames.put((msg.t_capture_s, msg.seq, msg.image))
            if self.recorder is not None:
                self.recorder.camera_frame(msg.t_capture_s, msg.seq, msg.image)

        sub = session.declare_subscriber(image_key(self.cfg.camera_name), on_sample)
        self._closers += [sub.undeclare, session.close]

    async def _start_device(self) -> None:
        grabber = make_grabber(self.cfg.capture, self.clock)
        try:
            info = await asyncio.to_thread(grabber.open)
            camera, note = fit_camera_to_frame(self.detector.camera, info.width_px,
                                               info.height_px)
        except CaptureError as exc:
            grabber.close()
            raise PoseSourceError(str(exc)) from None
        if note is not None:
            self.notes.append(note)
            self.detector = type(self.detector)(camera=camera, layout=self.cfg.layout)
        self._grabber, self.capture_info = grabber, info
        stop = threading.Event()

        def grab() -> None:  # a thread: read() blocks for a frame period
            while not stop.is_set():
                frame = grabber.read()
                if frame is None:
                    time.sleep(0.005)
                    continue
                self._frames.put((frame.t_capture_s, frame.seq, frame.image))
                if self.recorder is not None:
                    self.recorder.camera_frame(frame.t_capture_s, frame.seq, frame.image)
            grabber.close()

        th = threading.Thread(target=grab, name="camera-grab", daemon=True)
        th.start()
        self._closers.append(lambda: (stop.set(), th.join(timeout=1.0)))

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for close in reversed(self._closers):
            with contextlib.suppress(Exception):
                close()
        self._closers.clear()

    async def _run(self) -> None:
        while True:
            frame = self._frames.take()
            if frame is None:
                await asyncio.sleep(0.002)
                continue
            t_img, seq, image = frame
            cam = self.detector.camera
            if image.shape[:2] != (cam.height_px, cam.width_px):
                self.wrong_size += 1  # not what the intrinsics are for: never detected
                continue
            if self._last_seq is not None and seq > self._last_seq + 1:
                self.skipped += seq - self._last_seq - 1
            self._last_seq = seq
            self.t_camera_s = t_img
            state = self.history.at(t_img)  # the newest attitude is good enough for the ROIs
            if state is None:
                self.no_state += 1
                continue
            q_hint = state.q_wxyz
            det = await asyncio.to_thread(self.detector.detect, image, t_img, q_hint)
            self.processed += 1
            if det is None:
                self._record(t_img, seq, q_hint, False, None)
                continue
            self.detected += 1
            self.t_marker_s = t_img
            state = await self._state_at(t_img)
            # recorded before the measurement is handed over: the log keeps that order
            self._record(t_img, seq, q_hint, True, state)
            if state is None:
                self.no_state += 1
                continue
            p = pad_position_world(state.p_enu_m, state.q_wxyz, det.p_pad_body_m)
            self._out.append(TargetMeasurement(t_meas_s=t_img, p_enu_m=p))

    def _record(self, t_img: float, seq: int, q_hint: np.ndarray, detected: bool,
                state: FollowerState | None) -> None:
        """The detector's inputs and outcome for one frame, into the flight log (replay)."""
        if self.recorder is not None:
            self.recorder.camera_detection(t_img, seq, q_hint, detected, state, self.clock())

    async def _state_at(self, t_img: float) -> FollowerState | None:
        """The follower's state at the capture time, after waiting (until ``state_wait_s``
        after the capture) for the attitude sample that follows it: a held attitude 10–20 ms
        old tilts the ray to the pad by degrees while the follower is manoeuvring."""
        # the deadline counts from the capture: a frame already late does not wait again
        deadline = t_img + self.cfg.state_wait_s
        while not self.history.covers(t_img) and self.clock() < deadline:
            await asyncio.sleep(0.002)
        if not self.history.covers(t_img):
            self.state_held += 1
        return self.history.at(t_img)

    def drain(self) -> list[TargetMeasurement]:
        out, self._out = self._out, []
        return out

    def status(self) -> CameraStatus:
        g = self._grabber.counters if self._grabber is not None else None
        return CameraStatus(
            t_pose_s=self.t_marker_s, t_camera_s=self.t_camera_s, t_marker_s=self.t_marker_s,
            frames_processed=self.processed, frames_detected=self.detected,
            frames_skipped=self.skipped, frames_malformed=self.frames_malformed,
            frames_dropped=self._frames.dropped, frames_state_held=self.state_held,
            history_rejected=self.history.rejected, frames_wrong_size=self.wrong_size,
            capture_read_failures=g.read_failures if g else None,
            capture_dropped=g.dropped if g else None, capture_late=g.late if g else None,
            capture_stamps_refused=g.stamps_refused if g else None)
