"""Edge-fitted corners stay on the true corners under motion blur, where sub-pixel corners
are pulled into the marker, and the touchdown frame of a blurred camera landing is measured."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from aaal_flight.vision.detector import DetectorConfig, PadDetector
from aaal_flight.vision.edges import refine_corners_by_edges
from aaal_flight.vision.world import pad_position_world
from mocap.base.frames import quat_to_rotmat
from mocap.scene.pad import CameraModel
from sim_stub.camera_render import CameraRenderer, RenderEffects, camera_pose_world
from tests.aaal_flight.vision.conftest import follower_above, q_axis_angle

P_PAD = np.array([0.0, 0.0, 1.0])
Q_PAD = q_axis_angle((0, 0, 1), 0.5)
NO_EDGES = DetectorConfig(edge_refine_min_px=0.0, edge_refine_retry_min_px=0.0)


def _true_corners(det: PadDetector, p_f, q_f, marker_id: int) -> np.ndarray:
    cam = det.camera
    p_wc, r_wc = camera_pose_world(cam, p_f, q_f)
    r_cp = r_wc.T @ quat_to_rotmat(Q_PAD)
    t_cp = r_wc.T @ (P_PAD - p_wc)
    px, _ = cv2.projectPoints(det._corners[marker_id], cv2.Rodrigues(r_cp)[0], t_cp,
                              cam.camera_matrix, cam.dist_coeffs)
    return px.reshape(4, 2)


@pytest.mark.parametrize("blur_angle_rad", [0.0, 0.8, 2.0])
def test_that_edge_corners_are_unbiased_under_motion_blur(blur_angle_rad):
    renderer = CameraRenderer(rng=np.random.default_rng(1))
    det = PadDetector(config=NO_EDGES)
    p_f, q_f = follower_above(P_PAD, Q_PAD, [0.0, 0.0, 0.2], 0.1, 0.3)  # 0.15 m: ~130 px
    for blur_px, sub_worse in ((0.0, False), (10.0, True)):
        eff = RenderEffects(blur_length_px=blur_px, blur_angle_rad=blur_angle_rad,
                            noise_sigma_grey=2.0)
        img = renderer.render(0.0, p_f, q_f, P_PAD, Q_PAD, effects=eff).image
        obs = det.observe(img)
        assert obs
        ref = refine_corners_by_edges(img, np.array([o.corners_px for o in obs]), 8.0)
        e_edge, e_sub = [], []
        for o, corners in zip(obs, ref, strict=True):
            truth = _true_corners(det, p_f, q_f, o.marker_id)
            e_edge.append(np.linalg.norm(corners - truth, axis=1))
            e_sub.append(np.linalg.norm(o.corners_px - truth, axis=1))
        assert np.max(e_edge) < 0.5, (blur_px, np.max(e_edge))
        if sub_worse:  # the blur the edges undo is real: sub-pixel corners are off
            assert np.mean(e_sub) > 0.6 and np.mean(e_sub) > 4 * np.mean(e_edge), \
                (np.mean(e_sub), np.mean(e_edge))


def test_that_a_corner_far_from_any_edge_is_left_alone():
    img = np.full((200, 200), 255, np.uint8)
    corners = np.array([[[50.0, 50.0], [150.0, 50.0], [150.0, 150.0], [50.0, 150.0]]])
    out = refine_corners_by_edges(img, corners, 8.0)  # a blank image: no edges to fit
    assert np.array_equal(out, corners)


def test_that_the_blurred_touchdown_frame_is_measured():
    """The table-2 camera landing's last frame: camera 0.10 m above the pad face, 0.12 m off
    the landing point, 11 px of motion blur. Sub-pixel corners shrink the markers by ~2.7 px
    (fit refused at 2.4 px RMS, or 4 mm off when accepted); edge corners give the pad."""
    cam = CameraModel()
    renderer = CameraRenderer(cam, rng=np.random.default_rng(3))
    eff = RenderEffects(blur_length_px=11.0, blur_angle_rad=-0.82, noise_sigma_grey=2.0)
    p_f, q_f = follower_above(P_PAD, Q_PAD, [-0.085, 0.085, 0.15], 0.15, 2.0)
    img = renderer.render(0.0, p_f, q_f, P_PAD, Q_PAD, effects=eff).image
    ours = PadDetector(cam).detect(img, 0.0, q_f)
    assert ours is not None
    err = np.linalg.norm(pad_position_world(p_f, q_f, ours.p_pad_body_m) - P_PAD)
    assert err < 0.001, err
    assert ours.reprojection_error_px < 0.5
    loose = PadDetector(cam, config=DetectorConfig(edge_refine_min_px=0.0,
                                                   edge_refine_retry_min_px=0.0,
                                                   max_reprojection_error_px=50.0))
    sub = loose.detect(img, 0.0, q_f)
    assert sub is not None and sub.reprojection_error_px > 3 * ours.reprojection_error_px
    err_sub = np.linalg.norm(pad_position_world(p_f, q_f, sub.p_pad_body_m) - P_PAD)
    assert err_sub > 2 * err
