"""Calibration: ChArUco views rendered with a known camera give back its intrinsics; the YAML
file round-trips; missing or malformed files are refused with the file and the key."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from aaal_flight.vision.calibration import (
    BoardConfig,
    Calibration,
    CalibrationError,
    calibrate_charuco,
    read_calibration,
    write_calibration,
)
from mocap.base.tomlconf import ConfigError
from mocap.scene.pad import CameraModel
from sim_stub.camera_render import CameraRenderer, PlanarTexture, RenderEffects

TRUE_CAM = CameraModel(fx_px=610.0, fy_px=605.0, cx_px=322.0, cy_px=236.0,
                       distortion=(-0.12, 0.05, 0.0, 0.0, 0.0))


def board_texture(cfg: BoardConfig, px_per_m: float = 4000.0, margin_px: int = 40):
    """The board as a plane texture in OpenCV's board frame (origin top-left, y down)."""
    s = 1.0 / px_per_m
    a = np.array([[s, 0, (0.5 - margin_px) * s], [0, s, (0.5 - margin_px) * s], [0, 0, 1.0]])
    return PlanarTexture.from_image(cfg.image(px_per_m, margin_px), a, s)


def render_board_views(cfg: BoardConfig, cam: CameraModel, n: int, seed: int = 1,
                       effects: RenderEffects | None = None) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    renderer = CameraRenderer(cam, texture=board_texture(cfg), rng=rng)
    centre = np.array([cfg.squares_x, cfg.squares_y, 0.0]) * cfg.square_length_m / 2
    views = []
    for _ in range(n):
        rv = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        r = cv2.Rodrigues(rv)[0]
        # Views spread over the frame, corners included, as one is told to take them.
        t = np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.09, 0.09),
                      rng.uniform(0.35, 0.6)]) - r @ centre
        views.append(renderer.render_relative(0.0, r, t, effects).image)
    return views


def test_that_calibration_recovers_known_intrinsics():
    cfg = BoardConfig()
    res = calibrate_charuco(render_board_views(cfg, TRUE_CAM, 25, seed=2), cfg)
    k = res.calibration.camera_matrix
    # Stated accuracy from 25 views: focal lengths within 0.5 %, principal point within 2 px.
    assert abs(k[0, 0] - TRUE_CAM.fx_px) < 0.005 * TRUE_CAM.fx_px
    assert abs(k[1, 1] - TRUE_CAM.fy_px) < 0.005 * TRUE_CAM.fy_px
    assert abs(k[0, 2] - TRUE_CAM.cx_px) < 2.0 and abs(k[1, 2] - TRUE_CAM.cy_px) < 2.0
    assert res.calibration.reprojection_error_px < 0.5
    # The lens model as a whole: every pixel within 90 % of the half-diagonal maps to a ray
    # within 1 px (at the true focal length) of the true one.
    u, v = np.meshgrid(np.linspace(0, 639, 33), np.linspace(0, 479, 25))
    inside = np.hypot(u - 320, v - 240).ravel() <= 0.9 * 400
    pts = np.stack([u.ravel(), v.ravel()], 1)[inside].reshape(-1, 1, 2).astype(np.float64)
    true_und = cv2.undistortPoints(pts, TRUE_CAM.camera_matrix, TRUE_CAM.dist_coeffs,
                                   P=TRUE_CAM.camera_matrix)
    est_und = cv2.undistortPoints(pts, k, res.calibration.distortion,
                                  P=TRUE_CAM.camera_matrix)
    assert np.max(np.linalg.norm(true_und - est_und, axis=2)) < 1.0


def test_that_a_poor_calibration_is_refused():
    cfg = BoardConfig()
    views = render_board_views(cfg, TRUE_CAM, 8)
    with pytest.raises(CalibrationError, match="exceeds"):
        calibrate_charuco(views, cfg, max_rms_px=0.01)
    blank = [np.full((480, 640), 128, np.uint8)] * 8
    with pytest.raises(CalibrationError, match="only 0 images"):
        calibrate_charuco(blank, cfg)


def test_that_the_yaml_round_trips_and_sets_the_camera(tmp_path):
    path = tmp_path / "cam.yaml"
    cal = Calibration(TRUE_CAM.camera_matrix, TRUE_CAM.dist_coeffs, 640, 480, 0.21)
    write_calibration(path, cal)
    text = path.read_text()
    for key in ("camera_matrix", "distortion_coefficients", "image_width", "image_height"):
        assert key in text
    back = read_calibration(path)
    np.testing.assert_allclose(back.camera_matrix, cal.camera_matrix)
    np.testing.assert_allclose(back.distortion, cal.distortion)
    assert (back.image_width, back.image_height, back.reprojection_error_px) == (640, 480, 0.21)
    cam = back.apply_to(CameraModel())
    assert cam.fx_px == 610.0 and cam.q_body_cam_wxyz == CameraModel().q_body_cam_wxyz


GOOD = """%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
"""


@pytest.mark.parametrize("text, key, problem", [
    (None, "<top level>", "calibration file not found"),
    (GOOD.replace("image_width: 640\n", ""), "image_width", "missing key"),
    (GOOD.split("distortion_coefficients")[0], "distortion_coefficients", "missing key"),
    (GOOD.replace("rows: 3\n   cols: 3", "rows: 1\n   cols: 9"), "camera_matrix", "3x3"),
    (GOOD.replace("500., 0., 320.", "-500., 0., 320."), "camera_matrix", "not a camera"),
    ("this is: [not yaml", "<top level>", "not an OpenCV FileStorage"),
])
def test_that_bad_calibration_files_are_refused_with_file_and_key(tmp_path, text, key, problem):
    path = tmp_path / "cam.yaml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        read_calibration(path)
    assert str(path) in str(exc.value) and key in str(exc.value) and problem in str(exc.value)
