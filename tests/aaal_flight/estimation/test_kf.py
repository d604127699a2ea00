"""Constant-velocity KF (eqs. 21–22): no steady-state lag, variable dt, config checks."""

from __future__ import annotations

import numpy as np
import pytest

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.estimation.kf import KalmanFilter, KFConfig
from mocap.base.tomlconf import ConfigError, build
from tests.aaal_flight.estimation.harmonic import harmonic_figures

V = np.array([0.8, -0.5, 0.1])
P0 = np.array([1.0, 2.0, 0.5])
NOISE = 0.005


def _run_constant_velocity(times: np.ndarray, seed: int):
    rng = np.random.default_rng(seed)
    kf = KalmanFilter(KFConfig(meas_noise_m=NOISE))
    ep, ev = [], []
    for t in times:
        kf.update(TargetMeasurement(t_meas_s=float(t), p_enu_m=P0 + V * t
                                    + rng.normal(0.0, NOISE, 3)))
        if t > 3.0:
            e = kf.estimate(float(t))
            ep.append(e.p_enu_m - (P0 + V * t))
            ev.append(e.v_enu_m_s - V)
    return kf, np.array(ep), np.array(ev)


def _assert_no_lag(ep: np.ndarray, ev: np.ndarray) -> None:
    # A lag τ would show as a mean position error −V τ: 1 mm ↔ τ ≈ 1 ms at 0.8 m/s.
    assert np.all(np.abs(ep.mean(axis=0)) < 1.0e-3)
    assert np.all(np.abs(ev.mean(axis=0)) < 0.01)
    # Errors at the noise level: the filter smooths the 5 mm noise, not worse.
    assert np.sqrt(np.mean(ep**2)) < NOISE
    assert np.sqrt(np.mean(ev**2)) < 0.25


def test_that_a_constant_velocity_target_is_tracked_without_steady_state_lag():
    _, ep, ev = _run_constant_velocity(np.arange(0, 30, 1 / 30), seed=1)
    _assert_no_lag(ep, ev)


def test_that_variable_dt_is_handled_from_the_measurement_times():
    rng = np.random.default_rng(7)
    times = np.cumsum(rng.uniform(0.005, 0.08, 800))  # 12–200 Hz, irregular
    kf, ep, ev = _run_constant_velocity(times, seed=2)
    _assert_no_lag(ep, ev)
    # Prediction to a later time uses the velocity.
    t_last = float(times[-1])
    e = kf.estimate(t_last + 0.2)  # the target moves 19 cm meanwhile
    np.testing.assert_allclose(e.p_enu_m, P0 + V * (t_last + 0.2), atol=0.06)


def test_that_the_kf_velocity_lag_on_a_circle_is_small_and_documented():
    # docs/estimation.md: ≈ 18 ms at 30 Hz, 5 mm, q = 5, the same at every ω (the CV model
    # lags the velocity by a constant time); amplitude within 1 %.
    for omega in (1.0, 2.0):
        f = harmonic_figures(lambda: KalmanFilter(KFConfig()), omega, duration_s=30)
        assert 0.99 < f["v"].amplitude_ratio < 1.02
        assert 0.010 < f["v"].lag_s < 0.030


@pytest.mark.parametrize("table, key", [
    ({"meas_noise_m": -1.0}, "meas_noise_m"),
    ({"accel_noise_psd_m2_s3": "big"}, "accel_noise_psd_m2_s3"),
    ({"acel_noise": 1.0}, "acel_noise"),
])
def test_that_bad_kf_config_names_the_key(table, key):
    with pytest.raises(ConfigError) as exc:
        build(KFConfig, table, source="est.toml")
    assert key in str(exc.value) and "est.toml" in str(exc.value)


def _monte_carlo(runs: int = 100, steps: int = 150, seed: int = 4):
    """NIS and NEES of the KF on its own model (white acceleration of PSD q, white position
    noise σ, irregular 20–60 Hz sampling), per step, averaged over runs × 3 axes."""
    cfg = KFConfig(meas_noise_m=NOISE)
    q, r = cfg.accel_noise_psd_m2_s3, cfg.meas_noise_m ** 2
    rng = np.random.default_rng(seed)
    gaps = rng.uniform(1 / 60, 1 / 20, steps)  # the same times in every run
    nis = np.zeros((steps, runs, 3))
    nees = np.zeros((steps, runs, 3))
    for j in range(runs):
        kf = KalmanFilter(cfg)
        p = np.zeros(3)
        v = rng.normal(0.0, cfg.init_vel_std_m_s, 3)  # the filter starts at v = 0, σ_v
        t = 0.0
        kf.update(TargetMeasurement(t_meas_s=t, p_enu_m=p + rng.normal(0.0, NOISE, 3)))
        for k, dt in enumerate(gaps):
            q_d = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
            w = np.linalg.cholesky(q_d) @ rng.normal(size=(2, 3))
            p, v, t = p + dt * v + w[0], v + w[1], t + dt
            y = p + rng.normal(0.0, NOISE, 3)
            pred, p_pred = kf.estimate(t), kf.covariance(t)
            nis[k, j] = (y - pred.p_enu_m) ** 2 / (p_pred[0, 0] + r)
            kf.update(TargetMeasurement(t_meas_s=t, p_enu_m=y))
            est, cov = kf.estimate(t), np.linalg.inv(kf.covariance(t))
            err = np.stack((est.p_enu_m - p, est.v_enu_m_s - v))  # (2, 3)
            nees[k, j] = np.einsum("ia,ij,ja->a", err, cov, err)
    return nis.reshape(steps, -1), nees.reshape(steps, -1)


def test_that_the_kf_is_consistent_nis_and_nees_within_their_chi2_bounds():
    # Bar-Shalom's consistency tests: with M independent runs, M·mean NIS ~ χ²(M) and
    # M·mean NEES ~ χ²(2M) at every step if the filter's covariance is the true one. A wrong
    # noise model (r ×4) or a wrong covariance update breaks them.
    from scipy.stats import chi2

    nis, nees = _monte_carlo()
    m = nis.shape[1]
    for avg, dof in ((nis.mean(axis=1), 1), (nees.mean(axis=1), 2)):
        lo, hi = chi2.ppf([0.005, 0.995], dof * m) / m
        inside = (avg >= lo) & (avg <= hi)
        assert inside.mean() >= 0.95, (dof, inside.mean(), avg.min(), avg.max())
        # and over the whole run (time-correlated samples: a loose ±10 % on the mean)
        assert abs(avg.mean() / dof - 1.0) < 0.1, (dof, avg.mean())


def test_that_the_first_measurement_starts_the_filter_at_rest_with_its_own_covariance():
    cfg = KFConfig(meas_noise_m=0.01, init_vel_std_m_s=3.0)
    kf = KalmanFilter(cfg)
    assert kf.estimate(0.0) is None and kf.covariance(0.0) is None and kf.n_updates == 0
    y = np.array([1.0, -2.0, 3.5])
    kf.update(TargetMeasurement(t_meas_s=4.0, p_enu_m=y))
    e = kf.estimate(4.0)
    assert e.t_s == 4.0 and kf.n_updates == 1
    np.testing.assert_array_equal(e.p_enu_m, y)
    np.testing.assert_array_equal(e.v_enu_m_s, np.zeros(3))
    np.testing.assert_array_equal(e.a_enu_m_s2, np.zeros(3))
    np.testing.assert_allclose(kf.covariance(4.0), np.diag([0.01 ** 2, 3.0 ** 2]))


def test_that_duplicates_are_fused_and_out_of_order_measurements_counted():
    kf = KalmanFilter(KFConfig())
    kf.update(TargetMeasurement(t_meas_s=1.0, p_enu_m=np.zeros(3)))
    kf.update(TargetMeasurement(t_meas_s=1.0, p_enu_m=np.full(3, 0.01)))  # same time: fused
    assert kf.n_updates == 2 and kf.dropped_out_of_order == 0
    assert np.all(kf.estimate(1.0).p_enu_m > 0.0) and np.all(np.isfinite(kf.covariance(1.0)))
    for t in (0.5, 0.7):
        kf.update(TargetMeasurement(t_meas_s=t, p_enu_m=np.ones(3)))
    assert kf.n_updates == 2 and kf.dropped_out_of_order == 2
