"""Physics checks of the follower plant's translation, thrust and contact, eqs. (1)–(3), on the
first-order attitude model (exact closed forms to check against); the PX4 attitude model is
tests/sim_stub/test_px4_plant.py."""

import math

import numpy as np
import pytest

from mocap.base.frames import quat_from_yaw, quat_multiply, quat_to_rotmat, tilt_rad
from sim_stub.estimate import LinkParams
from sim_stub.quadrotor import (
    Ground,
    Quadrotor,
    QuadrotorParams,
    QuadrotorState,
    limit_tilt,
)

DT = 0.002


def FirstOrder(**kw) -> QuadrotorParams:  # noqa: N802 - reads as the params class it makes
    """The first-order attitude model with the setpoint applied at once."""
    return QuadrotorParams(model="first_order", link=LinkParams(setpoint_delay_s=0.0), **kw)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def q_axis_angle(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], a * math.sin(angle / 2)])


def run(quad, seconds, q_sp, thrust_norm, **kw):
    for _ in range(round(seconds / DT)):
        quad.step(DT, q_sp, thrust_norm, **kw)
    return quad.state


def test_that_hover_thrust_holds_position_and_attitude():
    prm = FirstOrder()
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([1.0, 2.0, 3.0])))
    st = run(quad, 5.0, LEVEL, prm.hover_thrust_norm)
    np.testing.assert_allclose(st.p_enu_m, [1.0, 2.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(st.v_enu_m_s, 0.0, atol=1e-9)
    assert st.thrust_n == pytest.approx(prm.mass_kg * prm.g_m_s2)


@pytest.mark.parametrize("hover, mass", [(0.3, 0.8), (0.5, 1.0), (0.7, 2.5)])
def test_that_hover_thrust_parameter_sets_the_thrust_slope(hover, mass):
    prm = FirstOrder(mass_kg=mass, hover_thrust_norm=hover, thrust_to_weight=1.0 / hover)
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 10.0])))
    st = run(quad, 2.0, LEVEL, hover)
    assert abs(st.v_enu_m_s[2]) < 1e-9 and st.p_enu_m[2] == pytest.approx(10.0)


def test_that_zero_thrust_is_free_fall():
    prm = FirstOrder(drag_per_s=0.0, thrust_tau_s=0.0)
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 100.0])))
    t = 2.0
    st = run(quad, t, LEVEL, 0.0)
    assert st.v_enu_m_s[2] == pytest.approx(-prm.g_m_s2 * t, rel=1e-9)
    # semi-implicit Euler: error O(dt)
    assert st.p_enu_m[2] == pytest.approx(100.0 - 0.5 * prm.g_m_s2 * t * t, abs=0.03)


def test_that_drag_gives_the_terminal_speed_of_free_fall():
    prm = FirstOrder(drag_per_s=0.5, thrust_tau_s=0.0)
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 1000.0])))
    st = run(quad, 20.0, LEVEL, 0.0)
    assert st.v_enu_m_s[2] == pytest.approx(-prm.g_m_s2 / 0.5, rel=1e-3)


@pytest.mark.parametrize("tilt_deg, yaw_deg", [(10.0, 0.0), (30.0, 45.0), (45.0, -120.0)])
def test_that_a_held_tilt_gives_the_expected_acceleration(tilt_deg, yaw_deg):
    prm = FirstOrder(drag_per_s=0.0)
    th = math.radians(tilt_deg)
    # pitch about body y (nose down tilts thrust towards +x body), then yaw
    q_sp = quat_multiply(quat_from_yaw(math.radians(yaw_deg)), q_axis_angle([0, 1, 0], th))
    thrust_norm = prm.hover_thrust_norm / math.cos(th)  # keeps altitude
    quad = Quadrotor(prm, QuadrotorState(
        p_enu_m=np.zeros(3) + [0, 0, 50], v_enu_m_s=np.zeros(3), q_wxyz=q_sp,
        omega_flu_rad_s=np.zeros(3), thrust_n=prm.thrust_n_of_norm(thrust_norm)))
    v0 = quad.state.v_enu_m_s.copy()
    st = run(quad, 1.0, q_sp, thrust_norm)
    a = (st.v_enu_m_s - v0) / 1.0
    expected = quat_to_rotmat(q_sp)[:, 2] * prm.g_m_s2 / math.cos(th) - [0, 0, prm.g_m_s2]
    np.testing.assert_allclose(a, expected, atol=1e-9)
    assert np.hypot(a[0], a[1]) == pytest.approx(prm.g_m_s2 * math.tan(th), rel=1e-9)


def test_that_attitude_settles_with_its_time_constant():
    prm = FirstOrder(rate_max_rad_s=100.0)  # a small step stays below the rate limit
    step = math.radians(10.0)
    q_sp = q_axis_angle([1, 0, 0], step)
    quad = Quadrotor(prm)
    st = run(quad, prm.attitude_tau_s, q_sp, prm.hover_thrust_norm)
    # after one tau, 1 - e^-1 of the step is covered
    assert tilt_rad(st.q_wxyz) == pytest.approx(step * (1 - math.exp(-1)), rel=1e-6)
    st = run(quad, 5 * prm.attitude_tau_s, q_sp, prm.hover_thrust_norm)
    assert tilt_rad(st.q_wxyz) == pytest.approx(step, abs=step * 0.01)


def test_that_body_rates_are_limited():
    prm = FirstOrder()
    quad = Quadrotor(prm)
    quad.step(DT, q_axis_angle([1, 0, 0], math.radians(45.0)), prm.hover_thrust_norm)
    assert quad.state.omega_flu_rad_s[0] == pytest.approx(prm.rate_max_rad_s)
    quad.step(DT, q_axis_angle([0, 0, 1], math.radians(170.0)), prm.hover_thrust_norm)
    assert abs(quad.state.omega_flu_rad_s[2]) == pytest.approx(prm.yaw_rate_max_rad_s)


def test_that_setpoints_beyond_the_tilt_limit_are_limited_keeping_heading():
    prm = FirstOrder()
    yaw = math.radians(30.0)
    q_sp = quat_multiply(quat_from_yaw(yaw), q_axis_angle([1, 1, 0], math.radians(80.0)))
    q_lim = limit_tilt(q_sp, prm.tilt_max_rad)
    assert tilt_rad(q_lim) == pytest.approx(prm.tilt_max_rad, rel=1e-9)
    # same direction of tilt: body z axes are coplanar with the world z axis
    z_sp, z_lim = quat_to_rotmat(q_sp)[:, 2], quat_to_rotmat(q_lim)[:, 2]
    assert np.dot(np.cross(z_sp, z_lim), [0, 0, 1]) == pytest.approx(0.0, abs=1e-12)
    assert math.atan2(z_sp[1], z_sp[0]) == pytest.approx(math.atan2(z_lim[1], z_lim[0]))
    quad = Quadrotor(prm)
    st = run(quad, 1.0, q_sp, prm.hover_thrust_norm)
    assert tilt_rad(st.q_wxyz) <= prm.tilt_max_rad + 1e-9


def test_that_thrust_is_capped_by_thrust_to_weight_and_lags():
    prm = FirstOrder()
    quad = Quadrotor(prm)
    quad.step(DT, LEVEL, 1.0)
    hover = prm.mass_kg * prm.g_m_s2
    assert hover < quad.state.thrust_n < prm.thrust_max_n  # lag: not there at once
    st = run(quad, 0.5, LEVEL, 1.0)
    assert st.thrust_n == pytest.approx(prm.thrust_max_n, rel=1e-6)
    assert prm.thrust_n_of_norm(1.0) == pytest.approx(2.0 * hover)
    low_cap = FirstOrder(thrust_to_weight=1.5)
    assert low_cap.thrust_n_of_norm(1.0) == pytest.approx(1.5 * hover)


def test_that_external_force_accelerates_the_vehicle():
    prm = FirstOrder(drag_per_s=0.0, mass_kg=2.0)
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 5.0])))
    st = run(quad, 1.0, LEVEL, prm.hover_thrust_norm, f_ext_enu_n=np.array([1.0, -2.0, 0.0]))
    np.testing.assert_allclose(st.v_enu_m_s, [0.5, -1.0, 0.0], atol=1e-9)


def test_that_the_vehicle_rests_on_the_floor_and_reports_touchdown():
    prm = FirstOrder(drag_per_s=0.0, thrust_tau_s=0.0)
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 0.5])))
    quad.state.v_enu_m_s[:] = [0.0, 0.0, -0.5]
    st = run(quad, 2.0, LEVEL, 0.3, ground=Ground(0.0))
    assert st.p_enu_m[2] == 0.0 and st.on_ground
    np.testing.assert_allclose(st.v_enu_m_s, 0.0)
    td = quad.touchdown
    assert td is not None and td.vz_m_s < -0.5  # accelerated down on 0.3 < hover thrust
    # v² = v0² + 2 a h with a = g (1 - 0.3/0.5)
    expected = -math.sqrt(0.25 + 2 * prm.g_m_s2 * 0.4 * 0.5)
    assert td.vz_m_s == pytest.approx(expected, rel=0.02)


def test_that_the_vehicle_rides_a_moving_pad_without_sinking():
    prm = FirstOrder()
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 1.0])))
    v_pad = np.array([1.0, 0.5, 0.0])
    for _ in range(1000):
        pad = Ground(1.0 + 0.0, v_pad)
        quad.step(DT, LEVEL, 0.2, ground=pad)
    st = quad.state
    assert st.on_ground and st.p_enu_m[2] == 1.0
    np.testing.assert_allclose(st.v_enu_m_s, v_pad)
    np.testing.assert_allclose(st.p_enu_m[:2], v_pad[:2] * 1000 * DT, atol=0.01)


def test_that_thrust_above_weight_lifts_off_the_ground():
    prm = FirstOrder()
    quad = Quadrotor(prm, QuadrotorState.hovering(prm))
    run(quad, 0.5, LEVEL, 0.2, ground=Ground(0.0))
    assert quad.state.on_ground
    st = run(quad, 1.0, LEVEL, 0.7, ground=Ground(0.0))
    assert not st.on_ground and st.p_enu_m[2] > 0.5


def test_that_a_non_positive_step_is_refused():
    with pytest.raises(ValueError, match="dt_s"):
        Quadrotor(FirstOrder()).step(0.0, LEVEL, 0.5)
