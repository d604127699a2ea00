"""Attitude planner and limiter: R_p e3 ∥ u_a, thrust monotone, yaw kept, priorities kept."""

import math

import numpy as np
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
