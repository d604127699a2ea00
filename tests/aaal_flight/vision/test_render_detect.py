"""Renderer + detector recover known poses: distances, tilts, blur, exposure, occlusion, and
the pad stays measured when the big markers leave the view close to touchdown."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from aaal_flight.vision.detector import DetectorConfig, PadDetector
from aaal_flight.vision.world import pad_attitude_world, pad_position_world
from mocap.base.frames import quat_to_rotmat
from mocap.scene.pad import CameraModel, PadLayout
from sim_stub.camera_render import CameraRenderer, RenderEffects
from tests.aaal_flight.vision.conftest import follower_above, q_axis_angle

P_PAD = np.array([3.0, -2.0, 1.5])
Q_PAD = q_axis_angle((0, 0, 1), 0.7)  # the carrier flies yawed; the pad is level
BIG_IDS = {49, 50, 51, 52}
CENTRE_ID = 24  # the 40 mm marker on the landing point


def _measure(renderer, detector, height_m, tilt_rad, yaw_rad, offset_xy=(0.03, -0.02),
             effects=None, t_s=1.25):
    # Height of the *camera* above the pad face: the follower body is 5 cm above its camera.
    p_f, q_f = follower_above(P_PAD, Q_PAD, [*offset_xy, height_m + 0.05], tilt_rad, yaw_rad)
    frame = renderer.render(t_s, p_f, q_f, P_PAD, Q_PAD, effects=effects)
    det = detector.detect(frame.image, frame.t_capture_s, q_f)
    return frame, det, p_f, q_f


@pytest.mark.parametrize("height_m", [0.12, 0.2, 0.4, 0.8, 1.5, 2.2, 3.0])
@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_that_the_pad_position_is_recovered_within_1_percent_of_distance(height_m, tilt_deg):
    renderer, detector = CameraRenderer(), PadDetector()
    frame, det, p_f, q_f = _measure(renderer, detector, height_m, np.radians(tilt_deg), 0.4)
    assert det is not None, "pad not detected"
    assert det.t_image_s == frame.t_capture_s == 1.25
    p_world = pad_position_world(p_f, q_f, det.p_pad_body_m)
    err = np.linalg.norm(p_world - P_PAD)
    assert err <= 0.01 * det.distance_m, f"{err * 1e3:.1f} mm at {det.distance_m:.2f} m"
    # The pad attitude comes out too (the flip is rejected by the gravity prior far away).
    q_w = pad_attitude_world(q_f, det.r_body_pad)
    r_err = quat_to_rotmat(q_w) @ quat_to_rotmat(Q_PAD).T
    angle_deg = np.degrees(np.arccos(np.clip((np.trace(r_err) - 1) / 2, -1, 1)))
    assert angle_deg < 3.0


def test_that_motion_blur_noise_and_exposure_changes_still_give_the_pose():
    renderer = CameraRenderer(rng=np.random.default_rng(7))
    detector = PadDetector()
    for eff in (RenderEffects(blur_length_px=4.0, blur_angle_rad=0.5, noise_sigma_grey=3.0),
                RenderEffects(exposure_gain=0.45, noise_sigma_grey=2.0),
                RenderEffects(exposure_gain=1.6, exposure_offset_grey=-60.0)):
        for height in (0.3, 1.0, 2.5):
            detector.reset()
            _, det, p_f, q_f = _measure(renderer, detector, height, 0.2, -1.0, effects=eff)
            assert det is not None, f"lost at {height} m with {eff}"
            err = np.linalg.norm(pad_position_world(p_f, q_f, det.p_pad_body_m) - P_PAD)
            assert err <= 0.015 * det.distance_m, (eff, height, err)


def test_that_close_to_touchdown_the_small_markers_alone_give_the_pad_pose():
    renderer, detector = CameraRenderer(), PadDetector()
    for height in (0.1, 0.15, 0.25):
        _, det, p_f, q_f = _measure(renderer, detector, height, 0.05, 0.0)
        assert det is not None
        assert not BIG_IDS & set(det.marker_ids), "big markers cannot be whole in view here"
        err = np.linalg.norm(pad_position_world(p_f, q_f, det.p_pad_body_m) - P_PAD)
        assert err < 0.005


def test_that_the_fused_pose_uses_every_seen_marker_and_survives_occlusion():
    renderer = CameraRenderer()
    # full-size search (the half-size one misses 20 px markers) and no cap on the fusion
    detector = PadDetector(config=DetectorConfig(max_markers_fused=0, coarse_scale=1.0))
    p_f, q_f = follower_above(P_PAD, Q_PAD, [0.0, 0.0, 1.2], 0.0, 0.3)
    frame = renderer.render(0.0, p_f, q_f, P_PAD, Q_PAD)
    full = detector.detect(frame.image, 0.0, q_f)
    assert full is not None and set(full.marker_ids) == set(PadLayout().ids)
    # By default the PnP takes the 12 biggest, then nearest the landing point, and is as good.
    capped = PadDetector(config=DetectorConfig(coarse_scale=1.0)).detect(frame.image, 0.0, q_f)
    assert capped is not None and len(capped.marker_ids) == 12
    assert BIG_IDS | {CENTRE_ID} <= set(capped.marker_ids)
    # The default half-size search finds the big markers only (the 20 px ones are 10 px
    # there) and gives the pad as well.
    coarse = PadDetector().detect(frame.image, 0.0, q_f)
    assert coarse is not None and BIG_IDS <= set(coarse.marker_ids)
    for det in (full, capped, coarse):
        assert np.linalg.norm(pad_position_world(p_f, q_f, det.p_pad_body_m) - P_PAD) < 0.004
    # A hand over the middle of the pad: the centre and inner ring vanish, the rest carry on.
    img = frame.image.copy()
    cv2.circle(img, (320, 240), 48, 90, -1)
    detector.reset()
    part = detector.detect(img, 0.0, q_f)
    assert part is not None and CENTRE_ID not in part.marker_ids and len(part.marker_ids) >= 3
    err = np.linalg.norm(pad_position_world(p_f, q_f, part.p_pad_body_m) - P_PAD)
    assert err < 0.012


def test_that_no_pad_in_view_gives_none_and_other_markers_are_ignored():
    renderer, detector = CameraRenderer(), PadDetector()
    p_f, q_f = follower_above(P_PAD, Q_PAD, [3.0, 0.0, 1.0], 0.0, 0.0)
    frame = renderer.render(0.0, p_f, q_f, P_PAD, Q_PAD)
    assert detector.detect(frame.image, 0.0) is None
    # A pad drawn with other ids than the detector's layout is not this pad.
    from mocap.scene.pad import PadMarker
    other = PadLayout(markers=(PadMarker(id=90, size_m=0.2),))
    p_f, q_f = follower_above(P_PAD, Q_PAD, [0.0, 0.0, 1.0], 0.0, 0.0)
    frame = CameraRenderer(layout=other).render(0.0, p_f, q_f, P_PAD, Q_PAD)
    assert detector.detect(frame.image, 0.0) is None


def test_that_a_distorted_lens_is_rendered_and_undone_by_the_detector():
    cam = CameraModel(distortion=(-0.2, 0.05, 0.0, 0.0, 0.0))
    renderer, detector = CameraRenderer(cam), PadDetector(cam)
    undistorted = PadDetector(CameraModel())  # same lens, distortion ignored
    p_f, q_f = follower_above(P_PAD, Q_PAD, [0.25, 0.1, 0.8], 0.15, 0.0)
    img = renderer.render(0.0, p_f, q_f, P_PAD, Q_PAD).image
    good = detector.detect(img, 0.0, q_f)
    bad = undistorted.detect(img, 0.0, q_f)
    err_good = np.linalg.norm(pad_position_world(p_f, q_f, good.p_pad_body_m) - P_PAD)
    assert err_good < 0.008
    if bad is not None:  # ignoring the distortion must cost accuracy, or the test shows nothing
        err_bad = np.linalg.norm(pad_position_world(p_f, q_f, bad.p_pad_body_m) - P_PAD)
        assert err_bad > 2 * err_good


def test_that_rendering_is_deterministic_for_a_seed():
    eff = RenderEffects(noise_sigma_grey=4.0)
    a = CameraRenderer(effects=eff, rng=np.random.default_rng(3))
    b = CameraRenderer(effects=eff, rng=np.random.default_rng(3))
    p_f, q_f = follower_above(P_PAD, Q_PAD, [0.0, 0.0, 1.0], 0.1, 0.0)
    assert np.array_equal(a.render(0, p_f, q_f, P_PAD, Q_PAD).image,
                          b.render(0, p_f, q_f, P_PAD, Q_PAD).image)


def test_that_a_pad_partly_behind_the_camera_is_not_mirrored_into_the_image():
    renderer = CameraRenderer()
    # Camera 5 cm above the face, looking almost along it: half the pad plane is behind.
    r_cp = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]) @ \
        quat_to_rotmat(q_axis_angle((1, 0, 0), -0.3))
    t_cp = np.array([0.0, 0.05, 0.02])
    img = renderer.render_relative(0.0, r_cp, t_cp).image
    # Rays above the horizon of the plane meet nothing: the top rows stay background.
    assert np.all(img[:20] == 128)


def test_that_a_descent_through_the_last_half_metre_never_loses_the_pad():
    """The last 0.5 m of a landing at 30 Hz: the follower wobbles (±6° tilt) and drifts 3 cm
    around the landing point while it sinks to a camera height of 0.1 m; every frame yields
    the pad within 5 mm, as the detection switches from the big markers to the small ones."""
    renderer, detector = CameraRenderer(rng=np.random.default_rng(4),
                                        effects=RenderEffects(noise_sigma_grey=2.0)), \
        PadDetector()
    heights = np.linspace(0.5, 0.1, 60)
    used_ids = []
    for k, h in enumerate(heights):
        t = k / 30.0
        tilt = np.radians(6.0) * np.sin(2 * np.pi * 0.7 * t)
        offset = 0.03 * np.array([np.cos(1.3 * t), np.sin(1.3 * t)])
        _, det, p_f, q_f = _measure(renderer, detector, h, tilt, 0.2 * t, offset_xy=offset,
                                    t_s=t)
        assert det is not None, f"pad lost at {h:.2f} m"
        err = np.linalg.norm(pad_position_world(p_f, q_f, det.p_pad_body_m) - P_PAD)
        assert err < 0.005, (h, err)
        used_ids.append(set(det.marker_ids))
    assert len(used_ids[0]) > 2 * len(used_ids[-1])  # the fused set shrinks as it sinks
