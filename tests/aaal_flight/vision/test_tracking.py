"""Regions of interest from the previous pose: a tracked sequence is searched in small boxes
with the same poses as full-frame searches, a jump falls back to the whole frame, and the
follower's attitude change moves the boxes with the image."""

from __future__ import annotations

import numpy as np

from aaal_flight.vision.detector import DetectorConfig, PadDetector
from aaal_flight.vision.world import pad_position_world
from mocap.base.frames import quat_multiply
from sim_stub.camera_render import CameraRenderer, RenderEffects
from tests.aaal_flight.vision.conftest import follower_above, q_axis_angle

P_PAD = np.array([1.0, 0.5, 0.8])
Q_PAD = q_axis_angle((0, 0, 1), -0.3)
FULL = DetectorConfig(roi_tracking=False, coarse_scale=1.0)  # the whole frame, every time


def _error_m(det, p_f, q_f) -> float:
    return float(np.linalg.norm(pad_position_world(p_f, q_f, det.p_pad_body_m) - P_PAD))


def test_that_a_tracked_sequence_is_searched_in_boxes_with_full_frame_accuracy():
    renderer = CameraRenderer(effects=RenderEffects(noise_sigma_grey=2.0),
                              rng=np.random.default_rng(2))
    tracked, full = PadDetector(), PadDetector(config=FULL)
    n = 45
    for k in range(n):
        t = k / 30.0
        h = 0.9 - 0.6 * k / n  # 0.9 m down to 0.3 m: the grid markers' boxes, then bigger
        offset = [0.05 * np.sin(1.1 * t), 0.04 * np.cos(0.8 * t), h + 0.05]
        p_f, q_f = follower_above(P_PAD, Q_PAD, offset, np.radians(8.0) * np.sin(3.0 * t),
                                  0.3 * t)
        img = renderer.render(t, p_f, q_f, P_PAD, Q_PAD).image
        plan = tracked.predict_rois(img.shape[1], img.shape[0], t, q_f)
        if k > 0:
            assert plan is not None, f"no region of interest at frame {k}"
            boxes, _ = plan
            area = sum((x1 - x0) * (y1 - y0) for (x0, y0, x1, y1), _ in boxes)
            assert area <= tracked.config.roi_max_area_frac * img.size
        a = tracked.detect(img, t, q_f)
        b = full.detect(img, t, q_f)
        assert a is not None and b is not None
        assert _error_m(a, p_f, q_f) < 0.01 * a.distance_m
        # the boxes lose some markers, not the pose
        assert np.linalg.norm(a.p_pad_body_m - b.p_pad_body_m) < 0.004 * a.distance_m
    # a few fits in the boxes reproject worse than roi_max_rms_px and are checked whole
    assert tracked.roi_searches == n - 1 and tracked.roi_fallbacks <= n // 10


def test_that_markers_missing_from_the_boxes_mean_a_whole_frame_search():
    renderer, det = CameraRenderer(), PadDetector()
    p_f, q_f = follower_above(P_PAD, Q_PAD, [0.0, 0.0, 0.65], 0.0, 0.2)
    assert det.detect(renderer.render(0.0, p_f, q_f, P_PAD, Q_PAD).image, 0.0, q_f)
    # next frame: something covers exactly where the markers were predicted
    img = renderer.render(1 / 30, p_f, q_f, P_PAD, Q_PAD).image.copy()
    boxes, _ = det.predict_rois(img.shape[1], img.shape[0], 1 / 30, q_f)
    for (x0, y0, x1, y1), _ in boxes:
        img[y0:y1, x0:x1] = 90
    d = det.detect(img, 1 / 30, q_f)
    assert det.roi_searches == 1 and det.roi_fallbacks == 1
    assert d is not None and _error_m(d, p_f, q_f) < 0.005
    assert not set(d.marker_ids) & {24, 17, 23, 25, 31}  # the covered middle of the grid


def test_that_the_prediction_follows_the_follower_attitude_change():
    """A 10° roll between frames moves the pad ~90 px in the image: with the attitude the
    predicted markers move with it (a few px off), without it they stay behind."""
    renderer = CameraRenderer()
    p_f, q_f = follower_above(P_PAD, Q_PAD, [0.0, 0.0, 1.0], 0.0, 0.0)
    q_roll = quat_multiply(q_f, q_axis_angle((1, 0, 0), np.radians(10.0)))
    img1 = renderer.render(1 / 30, p_f, q_roll, P_PAD, Q_PAD).image
    det = PadDetector()
    assert det.detect(renderer.render(0.0, p_f, q_f, P_PAD, Q_PAD).image, 0.0, q_f)
    seen = {o.marker_id: o.corners_px for o in PadDetector().observe(img1)}
    k = list(det.layout.ids).index(24)
    with_q = det.predict_markers(1 / 30, q_roll)[0][k]
    det._last_q = None  # as if no attitude were known
    without_q = det.predict_markers(1 / 30, None)[0][k]
    assert np.abs(with_q - seen[24]).max() < 2.0
    assert np.abs(without_q - seen[24]).max() > 60.0
    det._last_q = q_f
    d = det.detect(img1, 1 / 30, q_roll)
    assert d is not None and det.roi_fallbacks == 0 and _error_m(d, p_f, q_roll) < 0.01


def test_that_a_stale_pose_or_reset_means_a_full_search():
    renderer, det = CameraRenderer(), PadDetector()
    p_f, q_f = follower_above(P_PAD, Q_PAD, [0.0, 0.0, 0.8], 0.0, 0.0)
    img = renderer.render(0.0, p_f, q_f, P_PAD, Q_PAD).image
    assert det.detect(img, 0.0, q_f) is not None
    assert det.predict_rois(640, 480, 0.1, q_f) is not None
    assert det.predict_rois(640, 480, 0.1 + det.config.continuity_max_age_s, q_f) is None
    det.reset()
    assert det.predict_rois(640, 480, 0.1, q_f) is None
