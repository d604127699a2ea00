"""Geofence distances and the tilt/yaw coordinates, against independent helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from mocap.base.frames import quat_multiply, quat_normalize, quat_to_rotmat, tilt_rad
from safety import attitude, geofence
from safety.config import FenceConfig
from tests.conftest import examples

BOX = FenceConfig()  # x, y in [-3, 3], z in [-0.5, 4], margin 0.3
CYL = FenceConfig(shape="cylinder", center_x_m=1.0, radius_m=2.0)
# every face at its own distance from the origin, so that each face is the nearest somewhere
BOX2 = FenceConfig(x_min_m=-1.0, x_max_m=5.0, y_min_m=-2.0, y_max_m=4.0)
CYL2 = FenceConfig(shape="cylinder", center_x_m=1.0, center_y_m=-1.0, radius_m=2.0)


@pytest.mark.parametrize("cfg, p, d", [
    (BOX, (0.0, 0.0, 1.0), 1.5),
    (BOX, (2.5, 0.0, 2.0), 0.5),
    (BOX, (0.0, -3.2, 2.0), -0.2),
    (BOX, (0.0, 0.0, 4.5), -0.5),
    (CYL, (1.0, 0.0, 1.0), 1.5),
    (CYL, (2.0, 0.0, 2.0), 1.0),
    (CYL, (4.0, 0.0, 2.0), -1.0),
    (BOX, (2.5, 2.5, 2.0), 0.5),  # a corner: the box, not the circle through its faces
    (BOX2, (-0.9, 1.0, 2.0), 0.1),
    (BOX2, (4.6, 1.0, 2.0), 0.4),
    (BOX2, (2.0, -1.7, 2.0), 0.3),
    (BOX2, (2.0, 3.8, 2.0), 0.2),
    (BOX2, (2.0, 1.0, -0.4), 0.1),
    (CYL2, (1.0, 0.5, 2.0), 0.5),
    (CYL2, (2.2, -2.6, 2.0), 0.0),
])
def test_that_the_signed_distance_is_to_the_nearest_face(cfg, p, d):
    assert geofence.inside_m(cfg, *p) == pytest.approx(d)


def test_that_a_non_finite_point_is_a_breach():
    st_ = geofence.check(BOX, math.nan, 0, 1, 0, 0, 0)
    assert st_.violation and st_.conflict


@pytest.mark.parametrize("p", [(0.0, 0.0, math.nan), (0.0, math.inf, 1.0), (math.nan, 0.0, 1.0)])
def test_that_the_distance_of_a_non_finite_point_is_nan(p):
    # min() with a NaN keeps whichever comes first: a NaN height alone must not give a
    # finite distance from the walls
    assert math.isnan(geofence.inside_m(BOX, *p))


def test_that_the_prediction_adds_lookahead_and_braking_distance():
    cfg = FenceConfig(lookahead_s=0.5, brake_accel_m_s2=2.0)
    x, y, z = geofence.predicted_point(cfg, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0)
    assert (x, y, z) == pytest.approx((2.0 * 0.5 + 4.0 / 4.0, 0.0, 1.0))


def test_that_the_prediction_moves_along_the_velocity_in_three_dimensions():
    cfg = FenceConfig(lookahead_s=0.5, brake_accel_m_s2=4.0)
    v = (0.6, 1.2, -1.8)
    speed = math.sqrt(sum(c * c for c in v))
    k = 0.5 + speed * speed / (2.0 * 4.0) / speed  # lookahead + braking distance / speed
    p = geofence.predicted_point(cfg, 0.5, -1.0, 2.0, *v)
    assert p == pytest.approx((0.5 + v[0] * k, -1.0 + v[1] * k, 2.0 + v[2] * k))


def test_that_moving_away_from_a_wall_is_no_conflict():
    near = geofence.check(BOX, 2.8, 0, 1, 0, 0, 0)
    assert near.conflict  # inside the margin band, even at rest
    assert not geofence.check(BOX, 2.0, 0, 1, -1.0, 0, 0).conflict
    assert geofence.check(BOX, 2.0, 0, 1, 2.0, 0, 0).conflict  # stops at 3.4 m


unit_q = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: sum(v * v for v in q) > 1e-3).map(lambda q: quat_normalize(np.array(q)))


@settings(max_examples=examples(500), deadline=None)
@given(unit_q)
def test_that_decompose_then_compose_gives_the_same_rotation(q):
    tx, ty, yaw = attitude.decompose(*q)
    back = np.array(attitude.compose(tx, ty, yaw))
    assert np.allclose(quat_to_rotmat(back), quat_to_rotmat(q), atol=1e-7)
    assert math.hypot(tx, ty) == pytest.approx(tilt_rad(q), abs=1e-7)
    assert attitude.tilt_of(*q) == pytest.approx(tilt_rad(q), abs=1e-7)


@settings(max_examples=examples(300), deadline=None)
@given(unit_q, st.floats(0.05, 20.0))
def test_that_the_tilt_of_a_quaternion_does_not_depend_on_its_norm(q, scale):
    # tilt_of takes "a quaternion of any non-zero norm"
    assert attitude.tilt_of(*(scale * q)) == pytest.approx(tilt_rad(q), abs=1e-7)


@settings(max_examples=examples(300), deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-3, 3), st.floats(-3, 3))
def test_that_the_twist_is_the_yaw_applied_before_the_swing(yaw, tx, ty):
    q = np.array(attitude.compose(tx, ty, yaw))
    twist = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    swing = np.array(attitude.compose(tx, ty, 0.0))
    assert np.allclose(quat_to_rotmat(q), quat_to_rotmat(quat_multiply(swing, twist)))


@settings(max_examples=examples(300), deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.05, 1.0))
@example(0.0, 9.949442091372872e-10, 0.5)  # found by a CI run: inside the zero-tilt cut-off
def test_that_the_tilt_vector_points_the_thrust_axis(bx, by, bz):
    tx, ty = attitude.tilt_vector_for_thrust_direction(bx, by, bz)
    z = quat_to_rotmat(np.array(attitude.compose(tx, ty, 0.3)))[:, 2]
    norm = math.sqrt(bx * bx + by * by + bz * bz)
    # a horizontal part under 1e-9 is taken as none (attitude._EPS): the axis is then off by
    # at most 1e-9 / |b| rad, on top of the rounding
    assert np.allclose(z, np.array([bx, by, bz]) / norm, atol=1e-9 + 1e-9 / norm)


def test_that_upside_down_keeps_a_defined_yaw():
    tx, ty, yaw = attitude.decompose(0.0, 1.0, 0.0, 0.0, yaw_if_undefined=0.4)
    assert math.hypot(tx, ty) == pytest.approx(math.pi) and yaw == pytest.approx(0.4)
