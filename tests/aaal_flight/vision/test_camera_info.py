"""ROS camera_info calibration files: read as ``camera_calibration`` writes them, written so
that ROS tools read them, refused with file and key when they do not fit the pinhole model."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from aaal_flight.vision.calibration import Calibration, read_calibration, write_calibration
from mocap.base.tomlconf import ConfigError
from tests.aaal_flight.vision.test_calibration import TRUE_CAM

# the layout of camera_calibration's ost.yaml (ROS camera_calibration / camera_info_manager)
ROS = """image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [612.5, 0.0, 318.2, 0.0, 611.9, 241.7, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.11, 0.09, 0.001, -0.002, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [612.5, 0.0, 318.2, 0.0, 0.0, 611.9, 241.7, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def test_that_a_camera_calibration_file_is_read(tmp_path) -> None:
    path = tmp_path / "ost.yaml"
    path.write_text(ROS)
    cal = read_calibration(path)
    np.testing.assert_allclose(cal.camera_matrix, [[612.5, 0, 318.2], [0, 611.9, 241.7],
                                                   [0, 0, 1]])
    np.testing.assert_allclose(cal.distortion, [-0.11, 0.09, 0.001, -0.002, 0.0])
    assert (cal.image_width, cal.image_height) == (640, 480)


@pytest.mark.parametrize("n", [5, 8])
def test_that_a_written_camera_info_round_trips_and_reads_as_ros_expects(tmp_path, n) -> None:
    d = np.zeros(n)
    d[: min(n, TRUE_CAM.dist_coeffs.size)] = TRUE_CAM.dist_coeffs[:n]
    cal = Calibration(TRUE_CAM.camera_matrix, d, 640, 480)
    path = tmp_path / "cam.yaml"
    write_calibration(path, cal, "ros")
    doc = yaml.safe_load(path.read_text())
    assert doc["distortion_model"] == ("plumb_bob" if n == 5 else "rational_polynomial")
    assert doc["projection_matrix"]["cols"] == 4
    assert len(doc["camera_matrix"]["data"]) == 9
    back = read_calibration(path)
    np.testing.assert_allclose(back.camera_matrix, cal.camera_matrix)
    np.testing.assert_allclose(back.distortion, d)


@pytest.mark.parametrize("old, new, key, problem", [
    ("distortion_model: plumb_bob", "distortion_model: equidistant", "distortion_model",
     "not supported"),
    ("  cols: 5\n  data: [-0.11, 0.09, 0.001, -0.002, 0.0]", "  cols: 3\n  data: [0.1, 0, 0]",
     "distortion_coefficients", "plumb_bob has 4 or 5"),
    ("rows: 3\n  cols: 3\n  data: [612.5", "rows: 2\n  cols: 3\n  data: [612.5",
     "camera_matrix", "rows 2 × cols 3 but 9 values"),
    ("data: [1.0, 0.0, 0.0, 0.0, 1.0", "data: [0.9, 0.1, 0.0, 0.0, 1.0",
     "rectification_matrix", "stereo"),
    ("image_width: 640", "image_width: wide", "image_width", "integer"),
    ("612.5, 0.0, 318.2, 0.0, 611.9", "612.5, 0.0, 918.2, 0.0, 611.9", "camera_matrix",
     "not a camera matrix"),
])
def test_that_a_bad_camera_info_is_refused_with_file_and_key(tmp_path, old, new, key,
                                                             problem) -> None:
    assert old in ROS
    path = tmp_path / "ost.yaml"
    path.write_text(ROS.replace(old, new, 1))
    with pytest.raises(ConfigError) as exc:
        read_calibration(path)
    assert str(path) in str(exc.value) and key in str(exc.value) and problem in str(exc.value)
