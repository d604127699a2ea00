"""Camera capture: the capture-time rule, the OpenCV backend on a real video file, the
backends that cannot run here refused clearly (or run behind picamera2's own interface), and
frames whose size does not fit the calibration."""

from __future__ import annotations

import sys
import types

import cv2
import numpy as np
import pytest

from aaal_flight.edges.pose_sources import CameraSource, CameraSourceConfig, PoseSourceError
from aaal_flight.edges.state_history import StateHistory
from aaal_flight.vision.capture import (
    CaptureConfig,
    CaptureCounters,
    CaptureError,
    OpenCVGrabber,
    Picamera2Grabber,
    StampFilter,
    _has_gstreamer,
    fit_camera_to_frame,
)
from mocap.scene.pad import CameraModel


def test_that_a_plausible_driver_stamp_is_the_capture_time_less_the_latency() -> None:
    c = CaptureCounters()
    f = StampFilter(CaptureConfig(fps=30.0, device_latency_s=0.01), c)
    assert f.capture_time(99.98, 100.0) == pytest.approx(99.97)
    assert f.capture_time(None, 100.0) == pytest.approx(99.99)  # no stamp: the read time
    assert c.stamps_refused == 0 and c.late == 0


@pytest.mark.parametrize("t_driver", [100.5, 98.0, -1e6])  # future, too old, garbage
def test_that_an_implausible_driver_stamp_is_refused_and_counted(t_driver: float) -> None:
    c = CaptureCounters()
    f = StampFilter(CaptureConfig(max_stamp_age_s=0.5), c)
    assert f.capture_time(t_driver, 100.0) == pytest.approx(100.0)
    assert c.stamps_refused == 1


def test_that_a_frame_read_two_periods_after_its_stamp_is_late() -> None:
    c = CaptureCounters()
    f = StampFilter(CaptureConfig(fps=50.0), c)
    f.capture_time(100.0 - 0.03, 100.0)
    assert c.late == 0
    f.capture_time(100.0 - 0.05, 100.0)
    assert c.late == 1


def _video(path, size=(640, 480), n=12) -> str:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, size)
    assert w.isOpened()
    for i in range(n):
        img = np.full((size[1], size[0], 3), (40 + 10 * i) % 256, np.uint8)
        w.write(img)
    w.release()
    return str(path)


def test_that_the_opencv_backend_reads_a_video_with_read_times(tmp_path) -> None:
    now = iter(np.arange(1000.0, 1001.0, 0.01))
    g = OpenCVGrabber(CaptureConfig(backend="opencv", device=_video(tmp_path / "a.avi")),
                      clock=lambda: float(next(now)))
    info = g.open()
    assert (info.width_px, info.height_px, info.driver_stamps) == (640, 480, False)
    frames = [g.read() for _ in range(12)]
    assert all(f is not None for f in frames)
    assert [f.seq for f in frames] == list(range(1, 13))
    assert np.all(np.diff([f.t_capture_s for f in frames]) > 0)
    assert g.read() is None and g.counters.read_failures == 1  # end of the file
    g.close()


def test_that_an_absent_device_is_refused_by_name() -> None:
    g = OpenCVGrabber(CaptureConfig(backend="v4l2", device="/dev/video-none"))
    with pytest.raises(CaptureError, match="cannot open v4l2 device '/dev/video-none'"):
        g.open()


@pytest.mark.skipif(_has_gstreamer(cv2.getBuildInformation()),
                    reason="this OpenCV has GStreamer")
def test_that_gstreamer_is_refused_where_opencv_lacks_it() -> None:
    with pytest.raises(CaptureError, match="no GStreamer support"):
        OpenCVGrabber(CaptureConfig(backend="gstreamer", device="videotestsrc ! appsink")
                      ).open()


def test_that_picamera2_missing_is_refused_with_the_install_hint(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "picamera2", None)  # import fails
    with pytest.raises(CaptureError, match="picamera2 is not installed"):
        Picamera2Grabber(CaptureConfig(backend="picamera2")).open()


class _FakeRequest:
    def __init__(self, seq: int, t_ns: int) -> None:
        self.meta = {"SensorTimestamp": t_ns, "FrameSequence": seq}

    def make_array(self, name: str) -> np.ndarray:
        return np.zeros((480, 640, 3), np.uint8)

    def get_metadata(self) -> dict:
        return self.meta

    def release(self) -> None:
        pass


def test_that_picamera2_frames_carry_the_sensor_stamp_and_count_gaps(monkeypatch) -> None:
    """picamera2 cannot run here (no libcamera, no Pi camera): this fake has the calls and
    the metadata keys of picamera2's Picamera2 / CompletedRequest."""
    seqs = iter([7, 8, 11])
    configured = {}

    class Picamera2:
        def __init__(self, index: int) -> None:
            pass

        def create_video_configuration(self, main, buffer_count, controls):
            configured.update(main=main, controls=controls)
            return {"main": dict(main)}

        def configure(self, conf) -> None:
            pass

        def start(self) -> None:
            pass

        def capture_request(self) -> _FakeRequest:
            return _FakeRequest(next(seqs), int(99.99e9))

        def stop(self) -> None:
            pass

        def close(self) -> None:
            pass

    monkeypatch.setitem(sys.modules, "picamera2", types.SimpleNamespace(Picamera2=Picamera2))
    g = Picamera2Grabber(CaptureConfig(backend="picamera2", exposure="manual",
                                       exposure_us=2000.0), clock=lambda: 100.0)
    info = g.open()
    assert info.driver_stamps and configured["controls"]["ExposureTime"] == 2000
    assert configured["controls"]["AeEnable"] is False
    frames = [g.read() for _ in range(3)]
    assert frames[0].t_capture_s == pytest.approx(99.99)
    assert g.counters.dropped == 2  # 8 → 11
    g.close()


def test_that_another_resolution_of_the_same_aspect_scales_the_intrinsics() -> None:
    cam = CameraModel(fx_px=500.0, fy_px=500.0, cx_px=319.5, cy_px=239.5)
    same, note = fit_camera_to_frame(cam, 640, 480)
    assert same is cam and note is None
    big, note = fit_camera_to_frame(cam, 1280, 960)
    assert (big.fx_px, big.cx_px, big.cy_px) == (1000.0, 639.5, 479.5)
    assert "scaled ×2" in note and "640x480" in note
    with pytest.raises(CaptureError, match="640x360 but the calibration is for 640x480"):
        fit_camera_to_frame(cam, 640, 360)


async def test_that_a_camera_of_another_aspect_than_its_calibration_does_not_start(
        tmp_path) -> None:
    cfg = CameraSourceConfig(frames="device", capture=CaptureConfig(
        backend="opencv", device=_video(tmp_path / "w.avi", size=(640, 360))))
    src = CameraSource(cfg, StateHistory(span_s=2.0))
    with pytest.raises(PoseSourceError, match="640x360 but the calibration is for 640x480"):
        await src.start()


async def test_that_a_smaller_camera_of_the_same_aspect_starts_scaled(tmp_path) -> None:
    cfg = CameraSourceConfig(frames="device", capture=CaptureConfig(
        backend="opencv", device=_video(tmp_path / "s.avi", size=(320, 240), n=60)))
    src = CameraSource(cfg, StateHistory(span_s=2.0))
    await src.start()
    try:
        assert src.detector.camera.width_px == 320 and "scaled ×0.5" in src.notes[0]
        assert src.capture_info is not None and src.capture_info.width_px == 320
    finally:
        await src.stop()
