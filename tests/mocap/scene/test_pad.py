"""Pad geometry and camera model: the config refuses layouts that cannot be printed or read."""

import numpy as np
import pytest

from mocap.base.tomlconf import ConfigError, build
from mocap.scene.pad import CameraModel, PadLayout, PadMarker


def test_that_default_layout_has_unique_ids_and_the_landing_point_inside_a_marker():
    layout = PadLayout()
    assert len(set(layout.ids)) == len(layout.ids)
    # A marker of the smallest size covers the landing point, so it is in view at touchdown.
    on_origin = [m for m in layout.markers if abs(m.x_m) < m.size_m / 2
                 and abs(m.y_m) < m.size_m / 2]
    assert len(on_origin) == 1
    assert on_origin[0].size_m == min(m.size_m for m in layout.markers)


def test_that_marker_corners_follow_aruco_order_in_the_pad_frame():
    c = PadMarker(id=3, size_m=0.1, x_m=0.2, y_m=-0.1).corners_pad_m()
    np.testing.assert_allclose(c[0], [0.15, -0.05, 0.0])  # top-left: -x, +y
    np.testing.assert_allclose(c[2], [0.25, -0.15, 0.0])  # bottom-right: +x, -y
    turned = PadMarker(id=3, size_m=0.1, yaw_rad=np.pi / 2).corners_pad_m()
    np.testing.assert_allclose(turned[0], [-0.05, -0.05, 0.0], atol=1e-12)


@pytest.mark.parametrize("table, expected", [
    ({"markers": [{"id": 1, "size_m": 0.1}, {"id": 1, "size_m": 0.05, "x_m": 0.3}]},
     "unique"),
    ({"markers": [{"id": 1, "size_m": 0.1}, {"id": 2, "size_m": 0.1, "x_m": 0.05}]},
     "overlap"),
    ({"dictionary": "DICT_4X4_50", "markers": [{"id": 60, "size_m": 0.1}]},
     "not in DICT_4X4_50"),
    ({"markers": [{"id": 1, "size_m": -0.1}]}, "out of range"),
    ({"dictionary": "DICT_9X9_1"}, "expected one of"),
    ({"markers": [{"id": 1, "size": 0.1}]}, "unknown key"),
])
def test_that_bad_layouts_are_refused_with_the_key(table, expected):
    with pytest.raises(ConfigError, match=expected):
        build(PadLayout, table, source="pad.toml")


def test_that_the_default_camera_looks_down_with_image_top_forward():
    cam = CameraModel()
    r = cam.r_body_cam
    np.testing.assert_allclose(r @ [0, 0, 1], [0, 0, -1], atol=1e-12)  # optical axis down
    np.testing.assert_allclose(r @ [0, -1, 0], [1, 0, 0], atol=1e-12)  # image up = nose
    assert np.isclose(np.linalg.det(r), 1.0)


def test_that_resizing_keeps_the_horizontal_field_of_view():
    cam = CameraModel()
    big = cam.resized(1280, 720)
    assert np.isclose(big.width_px / big.fx_px, cam.width_px / cam.fx_px)
    assert (big.cx_px, big.cy_px) == (639.5, 359.5)
