"""Attitude planner and limiter: R_p e3 ∥ u_a, thrust monotone, yaw kept, priorities kept."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from aaal_flight.core.attitude_planner import (
    G_M_S2,
    VehicleModel,
    limit_acceleration,
    plan_attitude,
)
from mocap.base.frames import quat_to_rotmat, tilt_rad

VM = VehicleModel()
acc = st.floats(-30.0, 30.0)


@given(acc, acc, st.floats(0.5, 25.0), st.floats(-math.pi, math.pi))
def test_that_body_z_is_parallel_to_u_a_and_yaw_is_kept(ax, ay, az, yaw):
    u = np.array([ax, ay, az])
    q, thrust_n, _ = plan_attitude(u, yaw, VM)
    r = quat_to_rotmat(q)
    assert np.allclose(r[:, 2], u / np.linalg.norm(u), atol=1e-9)
    assert np.isclose(thrust_n, VM.mass_kg * np.linalg.norm(u))
    # heading: the body x axis projected on the horizontal plane points along yaw
    bx = r[:, 0]
    if np.hypot(bx[0], bx[1]) > 1e-6:
        assert np.isclose(math.cos(math.atan2(bx[1], bx[0]) - yaw), 1.0, atol=1e-9)


def test_that_thrust_is_monotone_in_the_acceleration_and_hovers_at_g():
    norms = np.linspace(1.0, 25.0, 50)
    thrusts = [plan_attitude(np.array([0.3 * n, 0.0, n]), 0.0, VM)[2] for n in norms]
    assert all(b >= a for a, b in zip(thrusts, thrusts[1:], strict=False))
    assert np.isclose(plan_attitude(np.array([0, 0, G_M_S2]), 0.0, VM)[2], VM.hover_thrust_norm)


@given(st.tuples(acc, acc, acc), st.tuples(acc, acc, acc))
def test_that_the_limited_command_respects_tilt_and_thrust(ff, fb):
    u = limit_acceleration(np.array(ff), np.array(fb), VM)
    q, _, thrust_norm = plan_attitude(u, 0.0, VM)
    assert math.degrees(tilt_rad(q)) <= VM.tilt_max_deg + 1e-6
    assert np.linalg.norm(u) <= VM.a_max_m_s2 + 1e-9
    assert 0.0 <= thrust_norm <= 1.0


def test_that_feedback_is_scaled_before_the_compensation():
    ff = np.array([8.0, 0.0, G_M_S2])   # compensation within the 45° budget (9.81 m/s²)
    fb = np.array([0.0, 6.0, 0.0])      # feedback that would exceed it
    u = limit_acceleration(ff, fb, VM)
    assert np.isclose(u[0], 8.0) and np.isclose(u[2], G_M_S2)  # ff and vertical whole
    assert 0.0 < u[1] < 6.0
    assert np.isclose(np.hypot(u[0], u[1]), G_M_S2 * math.tan(math.radians(45.0)))


def test_that_an_unreachable_compensation_is_scaled_in_its_direction():
    u = limit_acceleration(np.array([30.0, 0.0, G_M_S2]), np.array([0.0, 3.0, 0.0]), VM)
    assert np.isclose(u[1], 0.0) and u[0] > 0.0


def test_that_scaled_feedback_keeps_its_direction():
    # the applied horizontal is f + s·b with s in [0, 1], on the budget's circle
    ff = np.array([3.0, -2.0, G_M_S2])
    fb = np.array([20.0, 5.0, 0.0])
    u = limit_acceleration(ff, fb, VM)
    d = u[:2] - ff[:2]
    s = d @ fb[:2] / (fb[:2] @ fb[:2])
    assert 0.0 < s < 1.0
    np.testing.assert_allclose(d, s * fb[:2], atol=1e-12)
    assert np.hypot(u[0], u[1]) == pytest.approx(G_M_S2 * math.tan(math.radians(45.0)))


def test_that_near_full_thrust_the_small_tilt_budget_is_kept():
    # u_z near a_max leaves a horizontal budget √(a_max² − u_z²) under 1 m/s²: a compensation
    # beyond it is scaled in its direction; at u_z = a_max the budget is zero (no division)
    a_max = VM.a_max_m_s2
    u_z = a_max - 0.02
    h = math.sqrt(a_max ** 2 - u_z ** 2)
    assert h < 1.0
    u = limit_acceleration(np.array([0.95, 0.0, u_z]), np.array([0.0, 0.5, 0.0]), VM)
    np.testing.assert_allclose(u, [h, 0.0, u_z], atol=1e-12)
    u = limit_acceleration(np.array([0.0, 0.0, a_max + 5.0]), np.array([1.0, 0.0, 0.0]), VM)
    np.testing.assert_allclose(u, [0.0, 0.0, a_max], atol=1e-12)


def test_that_the_planner_caps_the_normalised_thrust_at_one():
    # plan_attitude expects a limited u_a; given more, it still never asks PX4 for more than 1
    _, thrust_n, thrust_norm = plan_attitude(np.array([0.0, 0.0, 3.0 * VM.a_max_m_s2]), 0.0, VM)
    assert thrust_norm == 1.0 and thrust_n == pytest.approx(VM.mass_kg * 3.0 * VM.a_max_m_s2)


def test_that_a_minimum_vertical_acceleration_at_the_maximum_is_refused():
    a_max = VehicleModel().a_max_m_s2
    with pytest.raises(ValueError, match="a_z_min_m_s2"):
        VehicleModel(a_z_min_m_s2=a_max)
