"""Closed-loop landings with the real controller, one per sensing model, and the sensing models."""

import math
from pathlib import Path

import numpy as np
import pytest

from aaal_flight.sim.camera_sensing import CameraSensing, pad_corners_m, pad_in_view
from aaal_flight.sim.runner import run_landing
from aaal_flight.sim.scenario import load_scenario
from aaal_flight.sim.sensing import IdealSensing, MocapSensing
from aaal_flight.sim.success import CLOSING_SPEED_MAX_M_S, PLANAR_ERROR_MAX_M, Outcome
from mocap.base.frames import quat_from_yaw
from sim_stub.carrier import Carrier, CarrierConfig
from sim_stub.quadrotor import QuadrotorParams, QuadrotorState

QUICK = Path(__file__).resolve().parents[3] / "scenarios" / "quick.toml"
MOCAP = ['sensing.kind="mocap"', "sensing.rate_hz=120.0", "sensing.latency_s=0.01",
         "sensing.noise_m=0.002", 'controller.estimator.kind="kf"']
CAMERA = ['sensing.kind="camera"', "sensing.rate_hz=30.0", "sensing.latency_s=0.05",
          'controller.estimator.kind="kf"', 'start.relative_to="pad"',
          "start.offset_enu_m=[-0.3, 0.0, 1.0]"]


def assert_landed(res):
    assert res.outcome is Outcome.LANDED, res.to_json()
    assert res.landed and res.landing_time_s is not None and res.landing_time_s < 20.0
    assert res.touchdown_error_m <= PLANAR_ERROR_MAX_M
    assert -res.touchdown_vz_m_s <= CLOSING_SPEED_MAX_M_S
    assert res.max_tilt_deg <= 50.5


PERFECT_EKF = ["follower.link.ekf_lag_s=0.0", "follower.link.ekf_noise_p_m=0.0",
               "follower.link.ekf_noise_v_m_s=0.0"]


def test_that_a_landing_with_ideal_sensing_succeeds():
    res = run_landing(load_scenario(QUICK, [*PERFECT_EKF, "controller.state_lag_s=0.0"]),
                      record=True)
    assert_landed(res)
    tr = res.trace.arrays()
    # the logic went through approach to landed, and with a perfect EKF (the controller told
    # so: no lag to predict across) the true error is the controller's
    assert tr["q"][0] == 0 and tr["q"][-1] == 2 and 1 in tr["q"]
    np.testing.assert_allclose(tr["e_p_true"][-1], tr["e_p_est"][-1], atol=1e-9)


def test_that_the_controller_sees_the_follower_through_the_ekf_lag_and_noise():
    res = run_landing(load_scenario(QUICK, ["follower.link.ekf_lag_s=0.03"]), record=True)
    assert_landed(res)
    tr = res.trace.arrays()
    gap = np.linalg.norm(tr["e_p_true"] - tr["e_p_est"], axis=1)
    assert gap.max() > 0.01  # 30 ms behind a follower moving at up to ~2 m/s
    assert gap.max() < 0.2


def test_that_a_landing_with_mocap_sensing_succeeds_and_is_deterministic():
    scn = load_scenario(QUICK, MOCAP)
    a, b = run_landing(scn), run_landing(scn)
    assert_landed(a)
    assert a.touchdown_error_m == b.touchdown_error_m and a.landing_time_s == b.landing_time_s
    c = run_landing(load_scenario(QUICK, MOCAP + ["seed=7"]))
    assert c.touchdown_error_m != a.touchdown_error_m  # the noise depends on the seed


def test_that_a_landing_with_the_camera_in_the_loop_succeeds():
    res = run_landing(load_scenario(QUICK, CAMERA))
    assert_landed(res)


def test_that_a_carrier_faster_than_the_vehicle_can_follow_is_not_landed():
    # ω_phys = sqrt(g tan 50° / 1 m) = 3.42 rad/s: at 4.5 rad/s no controller can keep up
    res = run_landing(load_scenario(QUICK, ["carrier.omega_rad_s=4.5", "carrier.ramp_s=0.5"]))
    assert not res.landed and res.landing_time_s is None
    # (TILT too: on the PX4 plant the attitude overshoots a limit-riding setpoint)
    assert res.outcome in (Outcome.TIMEOUT, Outcome.OFF_CENTER, Outcome.GEOFENCE, Outcome.TILT)


def test_that_the_follower_falling_onto_the_floor_is_a_crash():
    # a plant that can barely hover (hover thrust 0.95 while the controller assumes 0.5),
    # started 0.5 m above the floor far from a high carrier, sinks onto the floor
    res = run_landing(load_scenario(QUICK, ["follower.hover_thrust_norm=0.95",
                                            "follower.thrust_to_weight=1.05",
                                            "carrier.center_enu_m=[0.0, 0.0, 5.0]",
                                            "start.offset_enu_m=[4.0, 0.0, -4.5]"]))
    assert res.outcome is Outcome.FLOOR


def test_that_sinking_into_the_carrier_beside_the_pad_is_a_collision():
    res = run_landing(load_scenario(QUICK, ["follower.hover_thrust_norm=0.95",
                                            "follower.thrust_to_weight=1.05",
                                            "carrier.kind=\"hover\"",
                                            "pad.pad_radius_m=0.1", "pad.carrier_radius_m=2.0",
                                            "start.offset_enu_m=[1.0, 0.0, 0.2]"]))
    assert res.outcome is Outcome.CARRIER


def sample_world(t, p_f=(0.1, -0.2, 2.0)):
    prm = QuadrotorParams()
    st = QuadrotorState.hovering(prm, np.array(p_f))
    car = Carrier(CarrierConfig(kind="circle", omega_rad_s=1.0, ramp_s=0.0))
    return st, car.sample(t)


def test_that_ideal_sensing_is_exact_and_at_its_rate():
    sens = IdealSensing(100.0)
    got = []
    for k in range(50):  # 0.1 s at 500 Hz
        st, cs = sample_world(k * 0.002)
        for m in sens.poll(k * 0.002, st, cs):
            got.append(m)
            np.testing.assert_array_equal(m.p_enu_m, cs.p_enu_m)
            np.testing.assert_array_equal(m.v_enu_m_s, cs.v_enu_m_s)
    assert len(got) == 10


def test_that_mocap_measurements_arrive_late_by_the_latency_stamped_when_taken():
    sens = MocapSensing(rate_hz=100.0, latency_s=0.02, noise_m=0.0,
                        rng=np.random.default_rng(0))
    arrivals = []
    for k in range(250):
        t = k * 0.002
        st, cs = sample_world(t)
        for m in sens.poll(t, st, cs):
            arrivals.append((t, m))
    assert len(arrivals) == 48  # taken at 0, 0.01, ..., 0.47, arrived ≤ 0.498
    for t_arr, m in arrivals:
        assert t_arr - m.t_meas_s == pytest.approx(0.02, abs=1e-9)
        np.testing.assert_allclose(m.p_enu_m, sample_world(m.t_meas_s)[1].p_enu_m)
        assert m.v_enu_m_s is None


def test_that_the_camera_model_recovers_the_pad_position_within_a_centimetre():
    scn = load_scenario(QUICK, CAMERA + ["sensing.latency_s=0.0"])
    sens = CameraSensing(scn, np.random.default_rng(3))
    errs = []
    for k, p_f in enumerate([(1.0, 0.0, 2.0), (1.2, 0.1, 1.8), (0.8, -0.2, 1.5),
                             (1.0, 0.1, 1.4)]):
        st, _ = sample_world(0.0, p_f)
        cs = Carrier(CarrierConfig(kind="hover", center_enu_m=(1.0, 0.0, 1.0),
                                   yaw_rad=0.4)).sample(k / 30.0)
        for m in sens.poll(k / 30.0, st, cs):
            errs.append(float(np.linalg.norm(m.p_enu_m - cs.p_enu_m)))
    assert len(errs) == 4 and max(errs) < 0.01, errs


def test_that_the_pad_out_of_the_field_of_view_gives_no_measurement():
    scn = load_scenario(QUICK, CAMERA + ["sensing.latency_s=0.0"])
    sens = CameraSensing(scn, np.random.default_rng(3))
    cs = Carrier(CarrierConfig(kind="hover", center_enu_m=(0.0, 0.0, 1.0))).sample(0.0)
    st, _ = sample_world(0.0, (3.0, 0.0, 2.0))  # 3 m aside, 1 m up: far outside 65°×51°
    assert not pad_in_view(scn.sensing.camera.model, pad_corners_m(scn.sensing.camera.layout),
                           st, cs)
    assert sens.poll(0.0, st, cs) == [] and sens.frames == 1 and sens.detections == 0
    st, _ = sample_world(0.0, (0.0, 0.0, 2.0))
    assert pad_in_view(scn.sensing.camera.model, pad_corners_m(scn.sensing.camera.layout),
                       st, cs)
    assert math.isfinite(quat_from_yaw(0.0)[0])


SAFETY = ["safety.enabled=true", "safety.supervisor.limits.tilt_max_deg=50.0",
          "safety.supervisor.limits.thrust_max_norm=1.0"]
RUNAWAY = ['carrier.kind="line"', "carrier.speed_m_s=4.0", "carrier.accel_m_s2=4.0",
           "carrier.ramp_s=0.0"]


def test_that_a_landing_with_the_supervisor_in_the_loop_succeeds():
    assert_landed(run_landing(load_scenario(QUICK, SAFETY)))


def test_that_losing_the_pad_from_view_is_a_safety_abort_with_the_supervisor():
    # the carrier accelerates away at 4 m/s² out of the camera's view
    res = run_landing(load_scenario(QUICK, CAMERA + RUNAWAY + SAFETY))
    assert res.outcome is Outcome.SAFETY_ABORT and "POSE_LOST" in res.safety_reasons
    # without it the controller never lands on a ghost pad: a landing needs a fresh
    # measurement, so it either reacquires the real pad and lands on it, or does not land
    res = run_landing(load_scenario(QUICK, CAMERA + RUNAWAY))
    assert not res.landed or res.touchdown_error_m <= 0.15
