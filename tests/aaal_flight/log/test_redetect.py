"""Exact re-detection (aaal replay --set camera.…): rendered frames and the detector's inputs
through the flight log and back, PNG bit for bit, JPEG and thinned frames counted."""

import numpy as np

from aaal_flight.core.types import FollowerState
from aaal_flight.edges.pose_sources import CameraSourceConfig
from aaal_flight.log.reader import iter_messages
from aaal_flight.log.redetect import Redetector
from aaal_flight.log.writer import CAMERA_TOPIC, DETECTION_TOPIC, FlightLog
from aaal_flight.vision.detector import PadDetector
from aaal_flight.vision.world import pad_position_world
from sim_stub.camera_render import CameraRenderer, RenderEffects
from tests.aaal_flight.vision.conftest import follower_above, q_axis_angle

P_PAD = np.array([3.0, -2.0, 1.5])
Q_PAD = q_axis_angle((0, 0, 1), 0.7)


def _fly(d, fmt: str, every: int = 1) -> list[np.ndarray]:
    """What a camera source does per frame: detect (stateful detector, attitude hint), place
    the detection with the follower state, log frame and record. Returns the placements."""
    renderer = CameraRenderer(rng=np.random.default_rng(3),
                              effects=RenderEffects(noise_sigma_grey=2.0))
    detector = PadDetector()
    placed = []
    with FlightLog(d, camera_format=fmt, camera_frame_every=every) as log:
        for k in range(12):
            t = 10.0 + k / 30.0 + 1e-7 * k  # not on the ns grid of the image stamp
            p_f, q_f = follower_above(P_PAD, Q_PAD, [0.02 * k, -0.01 * k, 1.2 - 0.03 * k],
                                      0.1, 0.3 + 0.02 * k)
            img = renderer.render(t, p_f, q_f, P_PAD, Q_PAD).image
            log.camera_frame(t, k, img)
            det = detector.detect(img, t, q_f)
            state = FollowerState(t, np.asarray(p_f), np.zeros(3), np.asarray(q_f))
            log.camera_detection(t, k, q_f, det is not None, state if det else None, t + 0.02)
            if det is not None:
                placed.append(pad_position_world(state.p_enu_m, state.q_wxyz,
                                                 det.p_pad_body_m))
    return placed


def _redetect(d) -> tuple[Redetector, list[np.ndarray]]:
    r = Redetector(CameraSourceConfig())
    out = []
    for m in iter_messages(d, [CAMERA_TOPIC, DETECTION_TOPIC]):
        if m.topic == CAMERA_TOPIC:
            r.frame(m.json())
        else:
            status, meas = r.record(m.json())
            if status == "done" and meas is not None:
                out.append(meas.p_enu_m)
    return r, out


def test_that_png_frames_are_detected_again_bit_for_bit(tmp_path):
    placed = _fly(tmp_path / "png", "png")
    r, again = _redetect(tmp_path / "png")
    assert len(placed) >= 10 and r.missing == r.lossy == r.refused == 0
    assert len(again) == len(placed)
    assert all(np.array_equal(a, b) for a, b in zip(again, placed, strict=True))


def test_that_jpeg_frames_are_close_and_counted_lossy(tmp_path):
    placed = _fly(tmp_path / "jpeg", "jpeg")
    r, again = _redetect(tmp_path / "jpeg")
    assert r.lossy == 12 and r.missing == 0
    assert len(again) == len(placed)
    err = [np.linalg.norm(a - b) for a, b in zip(again, placed, strict=True)]
    assert max(err) < 0.05 and not all(e == 0.0 for e in err)


def test_that_thinned_frames_are_counted_missing(tmp_path):
    _fly(tmp_path / "thin", "png", every=2)
    r, _ = _redetect(tmp_path / "thin")
    assert r.missing == 6 and r.processed == 6


def test_that_a_hostile_frame_is_refused_not_raised(tmp_path):
    r = Redetector(CameraSourceConfig())
    r.frame({"seq": "x"})  # no timestamp
    r.frame({"seq": 0, "timestamp": {"sec": 1, "nsec": 0}, "data": "!!not base64!!",
             "format": "png"})
    assert r.record({"seq": 0, "t_capture_s": 1.0, "q_hint_wxyz": None, "detected": False,
                     "state": None, "t_done_s": 1.0}) == ("missing", None)
    assert r.record({"seq": 1}) == ("missing", None)  # no capture time: not a record
    assert r.record({"seq": 0, "t_capture_s": 1.0, "state": {"p_enu_m": "xyz"}}) == \
        ("missing", None)
    assert r.refused == 4
