"""Delay-compensated CA / harmonic KF (issue 10): velocity lag removed as the controller sees
it, ω estimated, late measurements re-propagated, lead, vertical noise, config and wiring.

Bounds are the figures of docs/estimation.md (30 Hz, 5 mm, 50 ms latency) with margin.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aaal_flight.core.config import ControllerConfig, EstimatorConfig
from aaal_flight.core.types import TargetMeasurement
from aaal_flight.estimation.factory import make_estimator
from aaal_flight.estimation.kf import KalmanFilter, KFConfig
from aaal_flight.estimation.motion_kf import MotionKF, MotionKFConfig, transition
from aaal_flight.loop.build import make_controller
from mocap.base.tomlconf import ConfigError, build
from tests.aaal_flight.estimation.harmonic import circle_track, closed_loop_lag


def _harmonic() -> MotionKF:
    return MotionKF(MotionKFConfig(model="harmonic"))


def test_that_the_harmonic_model_removes_the_kf_velocity_lag_the_controller_sees():
    # measured (seeds 1, 11; ω = 2): KF 78–84 ms and 0.29 m/s RMS, harmonic 0 ms, 0.04 m/s
    kf = closed_loop_lag(lambda: KalmanFilter(KFConfig()), 2.0, duration_s=20, seed=11)
    hm = closed_loop_lag(_harmonic, 2.0, duration_s=20, seed=11)
    assert 0.06 < kf["v_lag_s"] < 0.11
    assert abs(hm["v_lag_s"]) < 0.01
    assert hm["v_rms_m_s"] < 0.08 < kf["v_rms_m_s"]


def test_that_the_ca_model_lags_less_than_the_kf():
    # measured at ω = 1: pure CA 1–3 ms, Singer τ = 1 s 23–34 ms, KF 78–86 ms
    kf = closed_loop_lag(lambda: KalmanFilter(KFConfig()), 1.0, duration_s=20, seed=11)
    ca = closed_loop_lag(lambda: MotionKF(MotionKFConfig(accel_tau_s=1e9)), 1.0,
                         duration_s=20, seed=11)
    singer = closed_loop_lag(lambda: MotionKF(MotionKFConfig()), 1.0, duration_s=20, seed=11)
    assert abs(ca["v_lag_s"]) < 0.015
    assert ca["v_lag_s"] < singer["v_lag_s"] < kf["v_lag_s"] - 0.02


@pytest.mark.parametrize("omega", [1.0, 2.0, 3.0])
def test_that_the_harmonic_model_estimates_the_circle_rate(omega):
    est = _harmonic()
    tr = circle_track(omega, 1.0, 30.0, 0.005, 15.0, np.random.default_rng(2))
    for t, y in zip(tr.t_s, tr.p_meas, strict=True):
        est.update(TargetMeasurement(float(t), y))
    assert est.omega_rad_s == pytest.approx(omega, rel=0.05)  # measured within 2 %


def test_that_a_still_carrier_gives_the_ca_model_not_a_made_up_rate():
    est = _harmonic()
    rng = np.random.default_rng(4)
    for k in range(300):
        est.update(TargetMeasurement(k / 30, np.array([1.0, 2.0, 0.5]) + rng.normal(0, 0.005, 3)))
    assert est.omega_rad_s < 0.1


def _feed(est, order, tr):
    for k in order:
        est.update(TargetMeasurement(float(tr.t_s[k]), tr.p_meas[k]))


@pytest.mark.parametrize("model", ["ca", "harmonic"])
def test_that_late_measurements_are_re_propagated_to_the_in_order_result(model):
    tr = circle_track(1.5, 1.0, 30.0, 0.005, 6.0, np.random.default_rng(7))
    n = len(tr.t_s)
    in_order = MotionKF(MotionKFConfig(model=model))
    _feed(in_order, range(n), tr)
    # the same measurements, every block of 5 after the first arriving in reverse (≤ 133 ms
    # late; nothing can go before the very first, there is no state to restart from)
    shuffled = [*range(5), *(k for b in range(5, n, 5) for k in reversed(range(b, min(b + 5, n))))]
    late = MotionKF(MotionKFConfig(model=model))
    _feed(late, shuffled, tr)
    assert late.replays > 0 and late.dropped_out_of_order == 0
    a, b = in_order.estimate(6.0), late.estimate(6.0)
    for f in ("p_enu_m", "v_enu_m_s", "a_enu_m_s2"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=1e-9)
    # without the buffer the same stream loses the late ones
    nobuf = MotionKF(MotionKFConfig(model=model, buffer_s=0.0))
    _feed(nobuf, shuffled, tr)
    assert nobuf.dropped_out_of_order > 0


def test_that_the_lead_predicts_velocity_and_acceleration_but_not_position():
    tr = circle_track(2.0, 1.0, 30.0, 0.005, 8.0, np.random.default_rng(3))
    plain, led = _harmonic(), MotionKF(MotionKFConfig(model="harmonic", lead_s=0.1))
    _feed(plain, range(len(tr.t_s)), tr)
    _feed(led, range(len(tr.t_s)), tr)
    t = float(tr.t_s[-1]) + 0.05
    e, e_ahead, e_led = plain.estimate(t), plain.estimate(t + 0.1), led.estimate(t)
    np.testing.assert_allclose(e_led.p_enu_m, e.p_enu_m, atol=1e-12)
    np.testing.assert_allclose(e_led.v_enu_m_s, e_ahead.v_enu_m_s, atol=1e-12)
    np.testing.assert_allclose(e_led.a_enu_m_s2, e_ahead.a_enu_m_s2, atol=1e-12)
    assert np.linalg.norm(e_led.v_enu_m_s - e.v_enu_m_s) > 0.1  # 2 m/s turned by 0.2 rad


def test_that_the_vertical_axis_trusts_the_camera_depth_less():
    # same data on every axis: the vertical estimate must move less on a step
    est = MotionKF(MotionKFConfig(meas_noise_m=0.005, meas_noise_vertical_m=0.02))
    for k in range(60):
        est.update(TargetMeasurement(k / 30, np.zeros(3)))
    est.update(TargetMeasurement(2.0, np.full(3, 0.05)))
    p = est.estimate(2.0).p_enu_m
    assert p[2] < 0.8 * p[0] and p[0] == pytest.approx(p[1])  # measured 0.015 vs 0.022


def test_that_a_gap_in_the_measurements_does_not_extrapolate_quadratically():
    # Singer τ: a 1 m/s² acceleration estimate moves the prediction by < τ·t, not t²/2
    a01, a02, *_ = transition(2.0, 0.0, 1.0)
    assert a01 == pytest.approx(2.0) and a02 < 0.6 * 2.0**2 / 2
    *_, a22 = transition(2.0, 0.0, 1.0)
    assert a22 == pytest.approx(np.exp(-2.0))
    # and the series forms agree with the closed forms where they meet
    for w, al in ((0.0, 0.0), (1e-6, 0.0), (0.0, 1e-6)):
        np.testing.assert_allclose(transition(0.033, w, al), transition(0.033, 0.0, 0.0),
                                   atol=1e-9)
    np.testing.assert_allclose(transition(0.033, 2e-3, 0.0), transition(0.033, 4e-3, 0.0),
                               atol=1e-6)


def test_that_the_controller_builds_the_kind_and_feeds_acceleration_forward():
    for kind in ("ca", "harmonic"):
        cfg = ControllerConfig(estimator=EstimatorConfig(kind=kind))
        est = make_estimator(cfg.estimator)
        assert isinstance(est, MotionKF) and est.cfg.model == kind
        assert cfg.estimator.feeds_forward_accel
        assert make_controller(cfg)._ff_accel
    assert not EstimatorConfig(kind="kf").feeds_forward_accel
    assert not EstimatorConfig(kind="ca", accel_feedforward=False).feeds_forward_accel
    aise_off = EstimatorConfig(kind="aise")
    aise_off = dataclasses.replace(
        aise_off, aise=dataclasses.replace(aise_off.aise, accel_feedforward=False))
    assert not aise_off.feeds_forward_accel
    assert EstimatorConfig(kind="aise").feeds_forward_accel


@pytest.mark.parametrize("table, key", [
    ({"lead_s": 0.9}, "lead_s"),
    ({"model": "singer"}, "model"),
    ({"omega_max": 3.0}, "omega_max"),
])
def test_that_bad_motion_kf_config_names_the_key(table, key):
    with pytest.raises(ConfigError) as exc:
        build(MotionKFConfig, table, source="est.toml")
    assert key in str(exc.value) and "est.toml" in str(exc.value)


def test_that_each_late_measurement_is_counted_as_replayed_or_dropped():
    # buffer_s = 0.5: "late measurements up to this old are re-propagated, older dropped";
    # nothing goes before the very first (no state to restart from), at its time it may
    kf = MotionKF(MotionKFConfig(model="ca", buffer_s=0.5))
    p = np.array([1.0, 2.0, 0.5])
    for t in (0.0, 0.125):
        kf.update(TargetMeasurement(t, p))
    kf.update(TargetMeasurement(0.0625, p))  # between the two: replayed
    kf.update(TargetMeasurement(0.0, p))  # at the first's time: replayed
    kf.update(TargetMeasurement(-0.0625, p))  # before the first: dropped
    assert (kf.replays, kf.dropped_out_of_order) == (2, 1)
    for t in (1.0, 2.0):
        kf.update(TargetMeasurement(t, p))
    kf.update(TargetMeasurement(1.5, p))  # exactly buffer_s old: still replayed
    kf.update(TargetMeasurement(1.25, p))  # older: dropped
    kf.update(TargetMeasurement(0.5, p))
    assert (kf.replays, kf.dropped_out_of_order) == (3, 3)
