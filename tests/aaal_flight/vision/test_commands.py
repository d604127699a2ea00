"""aaal board / pad / calibrate: --help, files at print scale, the calibration round trip."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from aaal_flight.cli import main
from aaal_flight.vision.calibration import BoardConfig, read_calibration
from tests.aaal_flight.vision.test_calibration import TRUE_CAM, render_board_views


@pytest.mark.parametrize("command", ["board", "pad", "calibrate"])
def test_that_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0 and command in capsys.readouterr().out


def test_that_the_board_png_is_at_print_scale(tmp_path, capsys):
    out = tmp_path / "board.png"
    assert main(["board", "--out", str(out), "--dpi", "200", "--margin-mm", "0", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    # 7 × 40 mm = 280 mm at 200 dpi.
    assert img.shape[1] == round(0.28 / 0.0254 * 200) and abs(info["width_mm"] - 280) < 0.2
    corners, ids, _ = cv2.aruco.CharucoDetector(BoardConfig().board()).detectBoard(img)[:3]
    assert ids is not None and len(ids) == 6 * 4  # every inner chessboard corner


def test_that_the_pad_artwork_places_markers_where_the_layout_says(tmp_path, capsys):
    layout = tmp_path / "pad.toml"
    layout.write_text("[pad]\ndictionary = 'DICT_4X4_50'\nmargin_m = 0.02\n"
                      "markers = [{id = 3, size_m = 0.1, x_m = 0.0, y_m = 0.0},\n"
                      "           {id = 7, size_m = 0.05, x_m = 0.12, y_m = -0.04}]\n")
    dpi = 254  # 0.1 mm per pixel
    assert main(["pad", "--out", str(tmp_path / "art"), "--layout", str(layout),
                 "--dpi", str(dpi), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (tmp_path / "art.pdf").stat().st_size > 0
    assert (tmp_path / "art.pdf").read_bytes()[:5] == b"%PDF-"
    img = cv2.imread(info["png"], cv2.IMREAD_GRAYSCALE)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = det.detectMarkers(img)
    found = {int(i): c.reshape(4, 2) for c, i in zip(corners, ids.ravel(), strict=True)}
    assert set(found) == {3, 7}
    # Pixel → pad frame: x from the left edge (x_min = -0.07), y down from the top (0.07).
    x_min, y_max, mm = -0.07, 0.07, 1e-4
    centre_7 = found[7].mean(axis=0)
    np.testing.assert_allclose([x_min + (centre_7[0] + 0.5) * mm,
                                y_max - (centre_7[1] + 0.5) * mm], [0.12, -0.04], atol=3e-4)
    side_3 = np.linalg.norm(found[3][1] - found[3][0]) * mm
    assert abs(side_3 - 0.1) < 3e-4


def test_that_a_bad_pad_layout_is_refused_with_the_key(tmp_path, capsys):
    layout = tmp_path / "pad.toml"
    layout.write_text("[pad]\nmarkers = [{id = 3, size_m = -0.1}]\n")
    assert main(["pad", "--out", str(tmp_path / "x"), "--layout", str(layout)]) == 2
    assert "pad.markers[0].size_m" in capsys.readouterr().err


def _write_views(tmp_path, views):
    paths = []
    for i, v in enumerate(views):
        p = tmp_path / f"view{i:02d}.png"
        cv2.imwrite(str(p), v)
        paths.append(str(p))
    return paths


@pytest.mark.parametrize("fmt", ["opencv", "ros"])
def test_that_calibrate_writes_a_yaml_with_the_known_intrinsics(tmp_path, capsys, fmt):
    paths = _write_views(tmp_path, render_board_views(BoardConfig(), TRUE_CAM, 25, seed=2))
    out = tmp_path / "camera.yaml"
    assert main(["calibrate", *paths, "--board", "7x5:0.04:0.03:DICT_5X5_100",
                 "--out", str(out), "--json", "--format", fmt]) == 0
    assert ("distortion_model" in out.read_text()) == (fmt == "ros")  # camera_info's key
    info = json.loads(capsys.readouterr().out)
    assert info["ok"] and info["images_used"] == 25 and info["reprojection_error_px"] < 0.5
    cal = read_calibration(out)
    assert abs(cal.camera_matrix[0, 0] - TRUE_CAM.fx_px) < 0.005 * TRUE_CAM.fx_px
    assert (cal.image_width, cal.image_height) == (640, 480)


def test_that_calibrate_refuses_unusable_images_and_writes_nothing(tmp_path, capsys):
    paths = _write_views(tmp_path, [np.full((480, 640), 128, np.uint8)] * 6)
    out = tmp_path / "camera.yaml"
    assert main(["calibrate", *paths, "--out", str(out)]) == 1
    assert "refused" in capsys.readouterr().err and not out.exists()
    assert main(["calibrate", str(tmp_path / "missing.png"), "--out", str(out)]) == 1
