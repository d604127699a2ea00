"""The IPPE two-solution flip: a small marker seen small (27 px) with noisy corners has two poses
of nearly equal reprojection error. Picking the lower error flips the pad on many frames; the
detector's gravity limit and continuity must not."""

from __future__ import annotations

import cv2
import numpy as np

from aaal_flight.vision.detector import DetectorConfig, MarkerObservation, PadDetector
from mocap.base.frames import quat_to_rotmat
from mocap.scene.pad import CameraModel, PadLayout
from tests.aaal_flight.vision.conftest import q_axis_angle

CAM = CameraModel()
MARKER = PadLayout().marker(24)  # 40 mm: ~27 px at 0.75 m
N_FRAMES = 300
NOISE_PX = 0.3


def _frames(r_cam_pad, t_cam_pad, rng):
    proj, _ = cv2.projectPoints(MARKER.corners_pad_m(), cv2.Rodrigues(r_cam_pad)[0], t_cam_pad,
                                CAM.camera_matrix, CAM.dist_coeffs)
    for _ in range(N_FRAMES):
        yield [MarkerObservation(MARKER.id, proj.reshape(4, 2) + rng.normal(0, NOISE_PX, (4, 2)))]


def _flipped(det, n_true) -> bool:
    # The two solutions' normals lie ~40° apart here: past 20° the pose is the other one.
    return np.degrees(np.arccos(np.clip(det.r_cam_pad[:, 2] @ n_true, -1, 1))) > 20.0


def _flip_rates(r_cam_pad, t_cam_pad, q_follower=None, prime=False):
    naive = PadDetector(CAM, config=DetectorConfig(flip_ratio_min=1.0))  # lower error wins
    ours = PadDetector(CAM)
    n_true = r_cam_pad[:, 2]
    if prime:  # one earlier clean fix (e.g. from a closer, multi-marker frame)
        clean = next(_frames(r_cam_pad, t_cam_pad, np.random.default_rng(0)))
        clean = [MarkerObservation(MARKER.id, clean[0].corners_px.round(0))]
        assert not _flipped(ours.fuse(clean, -0.03), n_true)
    flips_naive = flips_ours = 0
    for k, obs in enumerate(_frames(r_cam_pad, t_cam_pad, np.random.default_rng(1))):
        flips_naive += _flipped(naive.fuse(obs, k / 30), n_true)
        flips_ours += _flipped(ours.fuse(obs, k / 30, q_follower), n_true)
    return flips_naive / N_FRAMES, flips_ours / N_FRAMES


def test_that_the_gravity_limit_rejects_the_flip_of_a_level_pad_seen_from_a_tilted_follower():
    q_f = q_axis_angle((1, 0.2, 0), np.radians(20.0))  # follower accelerating, pad level
    r_wc = quat_to_rotmat(q_f) @ CAM.r_body_cam
    r_cam_pad = r_wc.T  # pad frame = world axes
    t_cam_pad = np.array([0.025, -0.015, 0.75])
    naive, ours = _flip_rates(r_cam_pad, t_cam_pad, q_follower=q_f)
    assert naive > 0.05, "the scenario must be ambiguous for the test to mean anything"
    assert ours == 0.0


def test_that_continuity_keeps_the_pose_of_a_tilted_pad_without_attitude():
    # Carrier tilted 20° to the camera, no follower attitude given: only continuity helps.
    r_cam_pad = np.diag([1.0, -1.0, -1.0]) @ cv2.Rodrigues(np.array([0.35, 0.1, 0.0]))[0]
    t_cam_pad = np.array([0.025, -0.015, 0.75])
    naive, ours = _flip_rates(r_cam_pad, t_cam_pad, prime=True)
    assert naive > 0.05
    assert ours == 0.0


def test_that_an_unambiguous_view_is_decided_by_the_error_ratio():
    det = PadDetector(CAM)
    r_cam_pad = np.diag([1.0, -1.0, -1.0]) @ cv2.Rodrigues(np.array([0.5, 0.0, 0.0]))[0]
    obs = next(_frames(r_cam_pad, np.array([0.0, 0.0, 0.15]), np.random.default_rng(2)))
    out = det.fuse(obs, 0.0)
    assert out.flip_choice == "ratio" and out.ambiguity_ratio >= 20.0
    assert not _flipped(out, r_cam_pad[:, 2])
