"""Camera capture on a flight computer: one interface, three backends.

* ``v4l2`` — a UVC/CSI camera through OpenCV's V4L2 backend (``/dev/video0`` or ``0``): size,
  frame rate, pixel format (``MJPG`` keeps 640×480 at 30+ fps on USB 2), exposure and a
  one-frame driver queue are asked for, and what the driver granted is read back;
* ``gstreamer`` — an OpenCV GStreamer pipeline ending in ``appsink`` (Jetson CSI cameras,
  ``nvarguscamerasrc``); needs an OpenCV built with GStreamer (the pip wheels are not);
* ``picamera2`` — a Raspberry Pi camera through libcamera (``pip install 'aaal[picamera]'``
  on the Pi; Debian's ``python3-picamera2`` is the usual source there);
* ``opencv`` — anything else OpenCV opens (a file, a stream URL), for replays and tests.

Capture times: a frame carries the time its exposure ended, on the app's monotonic clock.
Where the backend gives the driver's buffer timestamp (V4L2: ``CAP_PROP_POS_MSEC`` is the
``v4l2_buffer`` time on ``CLOCK_MONOTONIC``; picamera2: ``SensorTimestamp``), that is used,
less ``device_latency_s``; a driver stamp that is in the future or older than
``max_stamp_age_s`` is not believed (counted as ``stamps_refused``) and the read time is used
instead. Elsewhere it is the read time less ``device_latency_s`` (measure it:
``aaal camera-check --latency``). Dropped frames (a driver sequence gap, or read failures) and
late ones (a frame older than two periods when read) are counted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from mocap.base.tomlconf import bounds, positive
from mocap.scene.pad import CameraModel


class CaptureError(RuntimeError):
    """The camera could not be opened as configured (a clear message: which and why)."""


@dataclass(frozen=True)
class CaptureConfig:
    backend: Literal["v4l2", "gstreamer", "picamera2", "opencv"] = "v4l2"
    # v4l2: an index ("0") or a device path; gstreamer: the pipeline (ending in appsink);
    # opencv: a file or URL; picamera2: the camera index
    device: str = "0"
    width_px: int = field(default=640, metadata=bounds(16, 10000))
    height_px: int = field(default=480, metadata=bounds(16, 10000))
    fps: float = field(default=30.0, metadata=bounds(1.0, 1000.0))
    pixel_format: str = "MJPG"  # a V4L2 FOURCC; "" leaves the driver's default
    exposure: Literal["auto", "manual"] = "auto"
    # manual exposure time in µs (V4L2 exposure_time_absolute is in 100 µs units); short
    # exposures keep the pad's edges sharp while the follower rotates
    exposure_us: float = field(default=5000.0, metadata=positive())
    buffer_frames: int = field(default=1, metadata=bounds(1, 32))  # the newest frame, not a queue
    # exposure → the driver stamp (or → read() where there is none); see the module docstring
    device_latency_s: float = field(default=0.0, metadata=bounds(0.0, 0.5))
    max_stamp_age_s: float = field(default=0.5, metadata=bounds(0.01, 5.0))

    def __post_init__(self) -> None:
        if self.pixel_format and len(self.pixel_format) != 4:
            raise ValueError(f"pixel_format: expected a four-character code such as MJPG or "
                             f"YUYV, got {self.pixel_format!r}")


@dataclass(frozen=True)
class CaptureInfo:
    """What the camera granted (it may differ from what was asked)."""

    backend: str
    width_px: int
    height_px: int
    fps: float
    pixel_format: str
    exposure: str
    driver_stamps: bool


@dataclass
class CaptureCounters:
    frames: int = 0
    read_failures: int = 0
    dropped: int = 0  # sequence gaps the driver reported
    late: int = 0  # older than two frame periods when read
    stamps_refused: int = 0  # driver stamps not believed (future, or too old)


@dataclass(frozen=True)
class Frame:
    t_capture_s: float
    seq: int
    image: np.ndarray


class FrameGrabber(Protocol):
    """One backend. ``open`` once, then ``read`` (blocking, a thread's job) until ``close``."""

    counters: CaptureCounters

    def open(self) -> CaptureInfo: ...

    def read(self) -> Frame | None: ...

    def close(self) -> None: ...


class StampFilter:
    """Turns a backend's (driver stamp or None, read time) into the capture time, and counts
    what it refuses. Pure: both times are given."""

    def __init__(self, cfg: CaptureConfig, counters: CaptureCounters) -> None:
        self.cfg = cfg
        self.counters = counters
        self._period_s = 1.0 / cfg.fps

    def capture_time(self, t_driver_s: float | None, t_read_s: float) -> float:
        t = t_read_s
        if t_driver_s is not None:
            age = t_read_s - t_driver_s
            if 0.0 <= age <= self.cfg.max_stamp_age_s:
                t = t_driver_s
            else:
                self.counters.stamps_refused += 1
        t -= self.cfg.device_latency_s
        if t_read_s - t > 2.0 * self._period_s + self.cfg.device_latency_s:
            self.counters.late += 1
        return t


def fourcc_text(code: float) -> str:
    c = int(code)
    return "".join(chr((c >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00")


class OpenCVGrabber:
    """The v4l2, gstreamer and opencv backends (``cv2.VideoCapture``)."""

    def __init__(self, cfg: CaptureConfig, clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.clock = clock
        self.counters = CaptureCounters()
        self._stamps = StampFilter(cfg, self.counters)
        self._cap = None
        self._seq = 0
        self._driver_stamps = cfg.backend == "v4l2"

    def open(self) -> CaptureInfo:
        import cv2
        cfg = self.cfg
        if cfg.backend == "gstreamer" and not _has_gstreamer(cv2.getBuildInformation()):
            raise CaptureError("camera.capture.backend = gstreamer, but this OpenCV has no "
                               "GStreamer support (the pip wheels do not): install the "
                               "distribution's OpenCV (python3-opencv) or use v4l2")
        api = {"v4l2": cv2.CAP_V4L2, "gstreamer": cv2.CAP_GSTREAMER}.get(cfg.backend,
                                                                          cv2.CAP_ANY)
        dev: int | str = int(cfg.device) if cfg.device.isdigit() else cfg.device
        cap = cv2.VideoCapture(dev, api)
        if not cap.isOpened():
            raise CaptureError(f"camera: cannot open {cfg.backend} device {cfg.device!r}")
        if cfg.backend == "v4l2":
            if cfg.pixel_format:
                cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*cfg.pixel_format))
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, cfg.width_px)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, cfg.height_px)
            cap.set(cv2.CAP_PROP_FPS, cfg.fps)
            cap.set(cv2.CAP_PROP_BUFFERSIZE, cfg.buffer_frames)
            # V4L2_CID_EXPOSURE_AUTO: 1 manual, 3 aperture priority (auto)
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1 if cfg.exposure == "manual" else 3)
            if cfg.exposure == "manual":
                cap.set(cv2.CAP_PROP_EXPOSURE, cfg.exposure_us / 100.0)
        self._cap = cap
        return CaptureInfo(cfg.backend, int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                           int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
                           float(cap.get(cv2.CAP_PROP_FPS)),
                           fourcc_text(cap.get(cv2.CAP_PROP_FOURCC)),
                           cfg.exposure, self._driver_stamps)

    def read(self) -> Frame | None:
        import cv2
        assert self._cap is not None, "open() first"
        ok, img = self._cap.read()
        t_read = self.clock()
        if not ok or img is None:
            self.counters.read_failures += 1
            return None
        t_drv = None
        if self._driver_stamps:
            ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
            t_drv = ms / 1000.0 if ms > 0 else None
        self._seq += 1
        self.counters.frames += 1
        return Frame(self._stamps.capture_time(t_drv, t_read), self._seq, img)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def _has_gstreamer(build_info: str) -> bool:
    for line in build_info.splitlines():
        if line.strip().startswith("GStreamer:"):
            return "YES" in line
    return False


class Picamera2Grabber:
    """A Raspberry Pi camera through picamera2 (libcamera); frames as BGR arrays."""

    def __init__(self, cfg: CaptureConfig, clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.clock = clock
        self.counters = CaptureCounters()
        self._stamps = StampFilter(cfg, self.counters)
        self._cam = None
        self._seq: int | None = None

    def open(self) -> CaptureInfo:
        try:
            from picamera2 import Picamera2
        except ImportError:
            raise CaptureError("camera.capture.backend = picamera2, but picamera2 is not "
                               "installed (on the Pi: apt install python3-picamera2, or "
                               "pip install 'aaal[picamera]')") from None
        cfg = self.cfg
        cam = Picamera2(int(cfg.device) if cfg.device.isdigit() else 0)
        period_us = int(1e6 / cfg.fps)
        controls: dict[str, object] = {"FrameDurationLimits": (period_us, period_us)}
        if cfg.exposure == "manual":
            controls.update({"AeEnable": False, "ExposureTime": int(cfg.exposure_us)})
        conf = cam.create_video_configuration(
            main={"size": (cfg.width_px, cfg.height_px), "format": "BGR888"},
            buffer_count=max(2, cfg.buffer_frames + 1), controls=controls)
        cam.configure(conf)
        cam.start()
        self._cam = cam
        w, h = conf["main"]["size"]
        return CaptureInfo("picamera2", int(w), int(h), cfg.fps, "BGR888", cfg.exposure, True)

    def read(self) -> Frame | None:
        assert self._cam is not None, "open() first"
        req = self._cam.capture_request()
        try:
            img = req.make_array("main")
            meta = req.get_metadata()
        finally:
            req.release()
        t_read = self.clock()
        # SensorTimestamp: ns, the kernel's monotonic clock, start of the frame's readout
        ns = meta.get("SensorTimestamp")
        seq = int(meta.get("FrameSequence", (self._seq or 0) + 1))
        if self._seq is not None and seq > self._seq + 1:
            self.counters.dropped += seq - self._seq - 1
        self._seq = seq
        self.counters.frames += 1
        t_drv = ns / 1e9 if isinstance(ns, int) and ns > 0 else None
        return Frame(self._stamps.capture_time(t_drv, t_read), seq, img)

    def close(self) -> None:
        if self._cam is not None:
            self._cam.stop()
            self._cam.close()
            self._cam = None


def make_grabber(cfg: CaptureConfig, clock: Callable[[], float] = time.monotonic
                 ) -> FrameGrabber:
    if cfg.backend == "picamera2":
        return Picamera2Grabber(cfg, clock)
    return OpenCVGrabber(cfg, clock)


def fit_camera_to_frame(camera: CameraModel, width_px: int, height_px: int
                        ) -> tuple[CameraModel, str | None]:
    """The calibration for frames of ``width_px × height_px``: the same size as calibrated,
    or scaled when only the resolution differs (same aspect ratio: the sensor binned or
    scaled the same field of view) with a note saying so. Any other size is refused with
    both sizes named: its intrinsics are unknown."""
    w0, h0 = camera.width_px, camera.height_px
    if (width_px, height_px) == (w0, h0):
        return camera, None
    sx, sy = width_px / w0, height_px / h0
    if abs(sx - sy) > 1e-6:
        raise CaptureError(f"camera frames are {width_px}x{height_px} but the calibration is "
                           f"for {w0}x{h0} (another aspect ratio: calibrate at this size)")
    # pixel centres at integer coordinates: scale about the image corner (-0.5, -0.5)
    k = camera.camera_matrix.copy()
    k[0, 0] *= sx
    k[1, 1] *= sy
    k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
    k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
    scaled = camera.with_intrinsics(k, camera.dist_coeffs, width_px, height_px)
    return scaled, (f"camera intrinsics scaled ×{sx:g} from the {w0}x{h0} calibration to "
                    f"the {width_px}x{height_px} frames")
