"""``aaal camera-check``: the latency estimate finds a known delay in frames that the stub's
renderer makes of a static pad under a rocking follower, through the command's own capture
loop; and the command reports a real video file's frames end to end."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from aaal_flight.cli import main
from aaal_flight.commands.camera_check import collect
from aaal_flight.edges.state_history import StateHistory
from aaal_flight.vision.camera_check import estimate_latency
from aaal_flight.vision.capture import CaptureCounters, CaptureInfo, Frame
from aaal_flight.vision.detector import PadDetector
from mocap.base.frames import quat_multiply
from sim_stub.camera_render import CameraRenderer
from tests.aaal_flight.vision.conftest import q_axis_angle

P_FOLLOWER = np.array([0.0, 0.0, 1.0])
P_PAD, Q_PAD = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])


def rocking(t: float) -> np.ndarray:
    """The follower rocked by hand: roll and pitch of ~8° at 1–2 Hz (body FLU → world ENU)."""
    roll = math.radians(8.0) * math.sin(2 * math.pi * 1.3 * t)
    pitch = math.radians(6.0) * math.sin(2 * math.pi * 0.9 * t + 0.7)
    return quat_multiply(q_axis_angle((1, 0, 0), roll), q_axis_angle((0, 1, 0), pitch))


class SimClock:
    def __init__(self) -> None:
        self.t = 10.0

    def __call__(self) -> float:
        return self.t


class RenderedCamera:
    """A FrameGrabber fed by the stub renderer: a frame exposed at t_e is delivered, stamped,
    ``latency_s`` later (the delay the check must find); the clock advances a frame period
    per read."""

    def __init__(self, clock: SimClock, latency_s: float, fps: float = 30.0) -> None:
        self.clock, self.latency_s, self.period = clock, latency_s, 1.0 / fps
        self.renderer = CameraRenderer()
        self.counters = CaptureCounters()
        self.seq = 0

    def open(self) -> CaptureInfo:
        return CaptureInfo("simulated", 640, 480, 1 / self.period, "GREY", "manual", True)

    def read(self) -> Frame:
        self.clock.t += self.period
        t_exposure = self.clock.t - self.latency_s
        img = self.renderer.render(t_exposure, P_FOLLOWER, rocking(t_exposure), P_PAD,
                                   Q_PAD).image
        self.seq += 1
        self.counters.frames += 1
        return Frame(self.clock.t, self.seq, img)

    def close(self) -> None:
        pass


@pytest.mark.parametrize("latency_s", [0.0, 0.040, 0.095])
def test_that_the_latency_estimate_finds_the_renderers_known_delay(latency_s: float) -> None:
    clock = SimClock()
    history = StateHistory(span_s=30.0, maxlen=20000)
    # the attitude stream at 250 Hz, the truth at each sample time (PX4's estimate)
    from aaal_flight.core.types import FollowerState
    for t in np.arange(9.0, 16.0, 0.004):
        history.add(FollowerState(float(t), P_FOLLOWER, np.zeros(3), rocking(float(t))))
    rep, sightings = collect(RenderedCamera(clock, latency_s), PadDetector(), 4.0, clock,
                             history.at)
    assert rep.frames == pytest.approx(120, abs=2) and rep.detection_rate > 0.95
    est = estimate_latency(sightings, history.at)
    assert abs(est.latency_s - latency_s) < 0.005, est.as_dict()
    if latency_s > 0:  # the correction is what makes the pad stand still
        assert est.spread_m < 0.3 * est.spread_at_zero_m


def test_that_too_few_sightings_are_refused_with_a_reason() -> None:
    with pytest.raises(ValueError, match="need 10 or more"):
        estimate_latency([], lambda t: None)


def test_that_camera_check_reports_a_video_of_a_static_pad(tmp_path, capsys) -> None:
    path = str(tmp_path / "pad.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
    r = CameraRenderer()
    for i in range(40):
        img = r.render(i / 30.0, P_FOLLOWER, Q_PAD, P_PAD, Q_PAD).image
        w.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    w.release()
    code = main(["camera-check", "camera_only", "--seconds", "20", "--json",
                 "--set", 'camera.capture.backend="opencv"',
                 "--set", f'camera.capture.device="{path}"',
                 "--set", 'camera.calibration_file=""'])
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out
    assert out["frames"] == 40 and out["detection_rate"] > 0.95
    assert out["pose_noise_m"] < 0.005  # MJPG artefacts only: the pad does not move
    assert out["capture"]["width_px"] == 640
