"""The PX4 plant against PX4's structure: attitude P + rate PID, allocation, motors, delays."""

import dataclasses
import math

import numpy as np
import pytest

from mocap.base.frames import quat_to_rotmat
from sim_stub.estimate import LinkParams, StateEstimate
from sim_stub.params import ParamStore
from sim_stub.px4_control import PX4_PARAM_FIELDS, AttitudeControl, Px4Gains
from sim_stub.px4_mixer import Mixer
from sim_stub.quadrotor import Ground, Quadrotor, QuadrotorParams, QuadrotorState

DT = 0.002
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
NO_DELAY = LinkParams(setpoint_delay_s=0.0)


def roll_deg(q):
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))


def q_roll(deg):
    a = math.radians(deg)
    return np.array([math.cos(a / 2), math.sin(a / 2), 0.0, 0.0])


def roll_step(prm, deg=10.0, seconds=1.5):
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 50.0])))
    out = []
    for _ in range(round(seconds / DT)):
        st = quad.step(DT, q_roll(deg), prm.hover_thrust_norm / math.cos(math.radians(deg)))
        out.append(roll_deg(st.q_wxyz))
    return np.array(out), quad


def rise_time_s(resp, target):
    t10 = np.argmax(resp >= 0.1 * target)
    t90 = np.argmax(resp >= 0.9 * target)
    return (t90 - t10) * DT


def test_that_hover_holds_position_and_attitude():
    prm = QuadrotorParams()
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([1.0, 2.0, 3.0])))
    for _ in range(2500):
        st = quad.step(DT, LEVEL, prm.hover_thrust_norm)
    np.testing.assert_allclose(st.p_enu_m, [1.0, 2.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(st.q_wxyz, LEVEL, atol=1e-12)
    assert st.thrust_n == pytest.approx(prm.mass_kg * prm.g_m_s2)


def test_that_the_default_gains_give_a_px4_like_step_response():
    # MC_ROLL_P 6.5 over a rate loop with P 0.15 / I 0.2 / D 0.003: rise (10–90 %) between
    # 0.1 and 0.35 s (a pure P loop at 6.5/s alone would take 0.34 s), overshoot below 10 %
    resp, _ = roll_step(QuadrotorParams(link=NO_DELAY))
    assert 0.1 <= rise_time_s(resp, 10.0) <= 0.35
    assert resp.max() <= 11.0
    assert resp[-1] == pytest.approx(10.0, abs=0.2)


def test_that_the_attitude_p_gain_sets_the_speed():
    slow, _ = roll_step(QuadrotorParams(link=NO_DELAY, px4=Px4Gains(mc_roll_p=4.0)))
    fast, _ = roll_step(QuadrotorParams(link=NO_DELAY, px4=Px4Gains(mc_roll_p=8.0)))
    assert rise_time_s(fast, 10.0) < 0.8 * rise_time_s(slow, 10.0)


def test_that_the_body_rate_follows_the_rate_limit():
    prm = QuadrotorParams(link=NO_DELAY)
    _, quad = roll_step(prm, deg=0.0, seconds=0.01)
    rates = []
    for _ in range(300):
        st = quad.step(DT, q_roll(90.0), prm.hover_thrust_norm)
        rates.append(st.omega_flu_rad_s[0])
    lim = math.radians(prm.px4.mc_rollrate_max_deg_s)
    assert 0.9 * lim <= max(rates) <= 1.1 * lim  # MC_ROLLRATE_MAX, with the rate loop's overshoot


def test_that_the_yaw_weight_scales_the_yaw_error_not_the_tilt():
    att = AttitudeControl(Px4Gains())
    yaw = math.radians(20.0)
    only_yaw = att.update((1.0, 0.0, 0.0, 0.0), (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))
    # MC_YAW_P / MC_YAW_WEIGHT on a yaw error scaled by MC_YAW_WEIGHT: ≈ MC_YAW_P · error
    assert only_yaw[2] == pytest.approx(2.8 * 2 * math.sin(0.4 * yaw / 2) / 0.4, rel=1e-6)
    only_tilt = att.update((1.0, 0.0, 0.0, 0.0), tuple(q_roll(5.0)))
    assert only_tilt[0] == pytest.approx(6.5 * 2 * math.sin(math.radians(2.5)), rel=1e-6)
    assert only_tilt[2] == pytest.approx(0.0, abs=1e-12)


def test_that_the_mixer_keeps_roll_and_gives_up_yaw_when_rotors_saturate():
    mix = Mixer(0.2, 5.0, 0.016)
    u, got = mix.allocate(0.4, 0.0, 1.0, 0.5)  # roll + full yaw: some rotor beyond [0, 1]
    assert got is not None
    assert got[0] == pytest.approx(0.4, abs=1e-9)  # roll kept
    assert 0.0 < got[2] < 1.0  # yaw reduced, not dropped
    assert all(0.0 <= ui <= 1.0 for ui in u)


def test_that_the_mixer_lowers_thrust_rather_than_roll_at_full_throttle():
    mix = Mixer(0.2, 5.0, 0.016)
    u, got = mix.allocate(0.3, 0.0, 0.0, 0.95)
    assert got is not None and got[0] == pytest.approx(0.3, abs=1e-9)
    assert sum(u) / 4 < 0.95  # the collective gave way


def test_that_unsaturated_allocation_gives_what_was_asked():
    mix = Mixer(0.2, 5.0, 0.016)
    u, got = mix.allocate(0.05, -0.03, 0.02, 0.5)
    assert got is None
    b = np.array(mix.b)
    torque = b[:3] @ np.array(u)
    np.testing.assert_allclose(torque / np.array(mix.torque_per_unit), [0.05, -0.03, 0.02],
                               atol=1e-12)


def test_that_a_yaw_demand_under_saturation_does_not_slow_the_roll():
    def roll_after(yaw_deg):
        prm = QuadrotorParams(link=NO_DELAY)
        quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 50.0])))
        y = math.radians(yaw_deg)
        q_sp = np.array([math.cos(y / 2), 0.0, 0.0, math.sin(y / 2)])
        r = math.radians(30.0)
        q_sp = np.array([  # yaw then roll (body): q_yaw ⊗ q_roll
            q_sp[0] * math.cos(r / 2), q_sp[0] * math.sin(r / 2),
            q_sp[3] * math.sin(r / 2), q_sp[3] * math.cos(r / 2)])
        saturated = False
        for _ in range(150):
            st = quad.step(DT, q_sp, 0.9)
            saturated |= max(quad.rotors.rotor_cmd) >= 1.0 or min(quad.rotors.rotor_cmd) <= 0.0
        return math.degrees(math.acos(quat_to_rotmat(st.q_wxyz)[2, 2])), saturated

    tilt_alone, _ = roll_after(0.0)
    tilt_with_yaw, saturated = roll_after(170.0)
    assert saturated  # the yaw demand drove rotors to their limits
    assert tilt_with_yaw >= 0.95 * tilt_alone  # and the tilt came as fast


def test_that_setpoints_reach_px4_after_the_link_delay():
    prm = QuadrotorParams(link=LinkParams(setpoint_delay_s=0.02), thrust_tau_s=0.0)
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 10.0])))
    thrusts = [quad.step(DT, LEVEL, 0.8).thrust_n for _ in range(20)]
    hover = prm.mass_kg * prm.g_m_s2
    assert thrusts[8] == pytest.approx(hover)  # 18 ms: still the old setpoint
    assert thrusts[10] > 1.5 * hover  # 22 ms: the new one


def test_that_a_thrust_curve_unknown_to_px4_moves_the_hover_point():
    prm = QuadrotorParams(link=NO_DELAY, motor_curve_fac=0.6, px4=Px4Gains(thr_mdl_fac=0.0))
    quad = Quadrotor(prm, QuadrotorState.hovering(prm, np.array([0.0, 0.0, 10.0])))
    for _ in range(500):
        st = quad.step(DT, LEVEL, prm.hover_thrust_norm)
    assert st.v_enu_m_s[2] < -1.0  # 0.6·0.25 + 0.4·0.5 = 0.35 of full: below the weight


def test_that_the_estimate_lags_and_is_noisy():
    est = StateEstimate(LinkParams(ekf_lag_s=0.03, ekf_noise_p_m=0.0, ekf_noise_v_m_s=0.0),
                        np.random.default_rng(0))
    for k in range(100):
        t = k * 0.01
        est.push(t, np.array([t, 0.0, 0.0]), np.zeros(3), LEVEL)
    p, _, _ = est.read(0.99)
    assert p[0] == pytest.approx(0.96)
    noisy = StateEstimate(LinkParams(ekf_noise_p_m=0.01), np.random.default_rng(1))
    noisy.push(0.0, np.zeros(3), np.zeros(3), LEVEL)
    draws = np.array([noisy.read(0.0)[0] for _ in range(2000)])
    assert draws.std() == pytest.approx(0.01, rel=0.1)


def test_that_px4_gains_are_parameters_of_the_stub():
    store = ParamStore()
    for name, (attr, _, _) in PX4_PARAM_FIELDS.items():
        assert store.get(name) == pytest.approx(getattr(Px4Gains(), attr))
    assert store.get("MC_ROLL_P") == pytest.approx(6.5)
    assert store.get("MC_ROLLRATE_MAX") == pytest.approx(220.0)
    with pytest.raises(ValueError):
        store.set("MC_ROLL_P", 50.0)


def test_that_a_param_set_reaches_the_vehicles_attitude_loop():
    from sim_stub.px4_vehicle import Px4Vehicle

    v = Px4Vehicle()
    v.step(DT, DT, Ground(0.0))
    assert v.quad.rotors is not None and v.quad.rotors.att.p[0] == pytest.approx(6.5)
    v.params.set("MC_ROLL_P", 4.0)
    v.params.set("MC_ROLLRATE_MAX", 100.0)
    v.step(2 * DT, DT, Ground(0.0))
    assert v.quad.rotors.att.p[0] == pytest.approx(4.0)
    assert v.quad.rotors.att.limit[0] == pytest.approx(math.radians(100.0))


def test_that_the_vehicles_own_gains_are_served_unless_the_store_has_its_own():
    from sim_stub.px4_vehicle import Px4Vehicle

    own = Px4Vehicle(quad_params=QuadrotorParams(px4=Px4Gains(mc_pitch_p=5.0)))
    assert own.params.get("MC_PITCH_P") == pytest.approx(5.0)
    given = Px4Vehicle(params=ParamStore(overrides={"MC_PITCH_P": 7.0}))
    given.step(DT, DT, Ground(0.0))
    assert given.quad.rotors.att.p[1] == pytest.approx(7.0)


def test_that_the_first_order_model_stays_available():
    prm = dataclasses.replace(QuadrotorParams(), model="first_order")
    resp, quad = roll_step(prm)
    assert quad.rotors is None and resp[-1] == pytest.approx(10.0, abs=0.1)
