"""Behaviour every carrier estimator shares: None before data, no mutation by estimate(),
duplicate times without NaN, out-of-order measurements dropped and counted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.estimation.aise import AISE, AISEConfig
from aaal_flight.estimation.kf import KalmanFilter, KFConfig
from aaal_flight.estimation.motion_kf import MotionKF, MotionKFConfig
from aaal_flight.estimation.passthrough import Passthrough

MAKERS = {
    "kf": lambda: KalmanFilter(KFConfig()),
    "aise": lambda: AISE(AISEConfig()),
    "ca": lambda: AISE(AISEConfig(input_estimation=False)),
    "passthrough": Passthrough,
    "motion_ca": lambda: MotionKF(MotionKFConfig()),
    "motion_harmonic": lambda: MotionKF(MotionKFConfig(model="harmonic")),
}
# Filters that re-propagate late measurements drop only those older than their buffer.
_NO_REPLAY = {"kf", "aise", "ca", "passthrough"}


def _feed(est, n: int, rng: np.random.Generator, t0: float = 0.0) -> float:
    t = t0
    for _ in range(n):
        t += 1 / 30
        p = np.array([0.7 * t, -0.3 * t, 1.0]) + rng.normal(0.0, 0.005, 3)
        est.update(TargetMeasurement(t_meas_s=t, p_enu_m=p, v_enu_m_s=np.array([0.7, -0.3, 0])))
    return t


@pytest.mark.parametrize("name", MAKERS)
def test_that_estimate_is_none_before_the_first_measurement(name):
    assert MAKERS[name]().estimate(1.0) is None


@pytest.mark.parametrize("name", MAKERS)
def test_that_estimate_does_not_change_the_filter(name):
    a, b = MAKERS[name](), MAKERS[name]()
    t = _feed(a, 60, np.random.default_rng(5))
    _feed(b, 60, np.random.default_rng(5))
    for tau in (-0.5, 0.0, 0.01, 0.3, 5.0):
        a.estimate(t + tau)
    m = TargetMeasurement(t_meas_s=t + 1 / 30, p_enu_m=np.array([0.7, -0.3, 1.0]) * (t + 0.03))
    a.update(m)
    b.update(m)
    ea, eb = a.estimate(t + 0.1), b.estimate(t + 0.1)
    for f in ("p_enu_m", "v_enu_m_s", "a_enu_m_s2"):
        np.testing.assert_array_equal(getattr(ea, f), getattr(eb, f))


@pytest.mark.parametrize("name", MAKERS)
def test_that_duplicate_timestamps_give_finite_estimates(name):
    est = MAKERS[name]()
    rng = np.random.default_rng(2)
    t = _feed(est, 10, rng)
    for _ in range(5):  # the same time again, different values
        est.update(TargetMeasurement(t_meas_s=t, p_enu_m=rng.normal(0.0, 0.01, 3) + 0.7 * t))
    t = _feed(est, 10, rng, t)
    e = est.estimate(t + 0.02)
    for f in ("p_enu_m", "v_enu_m_s", "a_enu_m_s2"):
        assert np.all(np.isfinite(getattr(e, f))), f
    # The very first measurement duplicated must not break the start either.
    est2 = MAKERS[name]()
    for _ in range(3):
        est2.update(TargetMeasurement(t_meas_s=0.0, p_enu_m=np.zeros(3)))
    _feed(est2, 3, rng)
    assert np.all(np.isfinite(est2.estimate(0.2).v_enu_m_s))


@pytest.mark.parametrize("name", MAKERS)
def test_that_an_out_of_order_measurement_is_dropped_and_counted(name):
    est = MAKERS[name]()
    t = _feed(est, 30, np.random.default_rng(3))
    before = est.estimate(t + 0.05)
    late_s = 0.1 if name in _NO_REPLAY else 0.6  # beyond the 0.5 s buffer
    est.update(TargetMeasurement(t_meas_s=t - late_s, p_enu_m=np.array([50.0, 50.0, 50.0])))
    after = est.estimate(t + 0.05)
    assert est.dropped_out_of_order == 1
    np.testing.assert_array_equal(before.p_enu_m, after.p_enu_m)
    np.testing.assert_array_equal(before.v_enu_m_s, after.v_enu_m_s)


@pytest.mark.parametrize("name", ["kf", "aise", "ca", "motion_ca", "motion_harmonic"])
def test_that_converged_becomes_true_only_after_enough_data(name):
    est = MAKERS[name]()
    assert not est.converged
    est.update(TargetMeasurement(t_meas_s=0.0, p_enu_m=np.zeros(3)))
    assert not est.converged
    _feed(est, 150, np.random.default_rng(4))
    assert est.converged


def test_that_passthrough_uses_the_measured_velocity_and_extrapolates():
    est = Passthrough()
    est.update(TargetMeasurement(t_meas_s=2.0, p_enu_m=np.array([1.0, 2.0, 3.0]),
                                 v_enu_m_s=np.array([0.5, -1.0, 0.0])))
    e = est.estimate(2.2)
    np.testing.assert_allclose(e.p_enu_m, [1.1, 1.8, 3.0])
    np.testing.assert_allclose(e.v_enu_m_s, [0.5, -1.0, 0.0])
    np.testing.assert_array_equal(e.a_enu_m_s2, np.zeros(3))
    assert math.isclose(e.t_s, 2.2)


def test_that_passthrough_holds_a_position_without_velocity_and_drops_older_samples():
    est = Passthrough()
    assert est.estimate(1.0) is None and not est.converged
    v = np.array([0.5, 0.0, 0.0])
    est.update(TargetMeasurement(t_meas_s=2.0, p_enu_m=np.array([1.0, 2.0, 3.0]), v_enu_m_s=v))
    v[0] = 9.0  # the caller reuses its buffer: the estimator kept its own copy
    e = est.estimate(3.0)
    np.testing.assert_allclose(e.v_enu_m_s, [0.5, 0.0, 0.0])
    e.v_enu_m_s[1] = 7.0  # nor does a caller's change to an estimate reach the next one
    np.testing.assert_allclose(est.estimate(3.0).v_enu_m_s, [0.5, 0.0, 0.0])
    for t in (1.5, 1.9):  # older: dropped, each counted
        est.update(TargetMeasurement(t_meas_s=t, p_enu_m=np.zeros(3)))
    assert est.dropped_out_of_order == 2
    np.testing.assert_allclose(est.estimate(3.0).p_enu_m, [1.5, 2.0, 3.0])
    est.update(TargetMeasurement(t_meas_s=2.0, p_enu_m=np.array([4.0, 5.0, 6.0])))  # same t
    assert est.dropped_out_of_order == 2 and est.converged
    e = est.estimate(2.5)  # no velocity measured: held in place
    np.testing.assert_array_equal(e.p_enu_m, [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(e.v_enu_m_s, np.zeros(3))


def test_that_passthrough_answers_in_floats_when_measured_in_integers():
    est = Passthrough()
    est.update(TargetMeasurement(t_meas_s=2, p_enu_m=np.array([1, 2, 3]),
                                 v_enu_m_s=np.array([1, 0, -1])))
    e = est.estimate(3)
    assert e.p_enu_m.dtype == float and e.v_enu_m_s.dtype == float
    np.testing.assert_array_equal(e.p_enu_m, [2.0, 2.0, 2.0])
