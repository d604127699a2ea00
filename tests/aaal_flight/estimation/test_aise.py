"""AISE (eqs. 20, 22–27): harmonic acceleration estimate within its measured bounds, the input
estimate of a constant jerk, no lag on a constant velocity, config checks.

The bounds are the figures measured in docs/estimation.md (30 Hz, 5 mm, default config) with
a margin; they are what AISE really achieves here, not what the thesis hoped for.
"""

from __future__ import annotations

import numpy as np
import pytest

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.estimation.aise import AISE, AISEConfig
from mocap.base.tomlconf import ConfigError, build
from tests.aaal_flight.estimation.harmonic import harmonic_figures


@pytest.mark.parametrize("omega, a_ratio, a_lag_s, a_rms_max", [
    # measured (3 seeds): ω=1: 0.99–1.02, 177–188 ms, RMS 0.170–0.172 m/s² (of Rω² = 1);
    # ω=2: 1.016–1.046, 66–86 ms, RMS 0.81–0.88 m/s² (of 4)
    (1.0, (0.90, 1.10), (0.120, 0.260), 0.20),
    (2.0, (0.95, 1.10), (0.040, 0.110), 0.95),
])
def test_that_aise_acceleration_of_a_circle_has_the_documented_phase_and_amplitude(
        omega, a_ratio, a_lag_s, a_rms_max):
    f = harmonic_figures(lambda: AISE(AISEConfig()), omega, duration_s=30, seed=11)
    a, v = f["a"], f["v"]
    assert a_ratio[0] < a.amplitude_ratio < a_ratio[1]
    assert a_lag_s[0] < a.lag_s < a_lag_s[1]
    assert a.rms_error < a_rms_max
    # velocity: measured amplitude 1.02–1.04, lag ≤ 6 ms at these ω
    assert 0.99 < v.amplitude_ratio < 1.07
    assert abs(v.lag_s) < 0.015


def _constant_jerk_run(cfg: AISEConfig, jerk: float = 0.6):
    est = AISE(cfg)
    rng = np.random.default_rng(3)
    d_hat, a_err = [], []
    for k in range(300):
        t = k / 30
        est.update(TargetMeasurement(t_meas_s=t, p_enu_m=np.array([jerk * t**3 / 6, 0, 0])
                                     + rng.normal(0.0, 0.005, 3)))
        if t > 5.0:
            d_hat.append(est.jerk_estimate_m_s3[0])
            a_err.append(est.estimate(t).a_enu_m_s2[0] - jerk * t)
    return np.array(d_hat), np.array(a_err)


def test_that_the_input_estimate_finds_a_constant_jerk():
    # a light input weight: measured mean d̂ = 0.48 m/s³ for a true 0.6, a error −0.07 m/s²
    d_hat, a_err = _constant_jerk_run(AISEConfig(r_d=1.0))
    assert 0.3 < d_hat.mean() < 0.9
    assert abs(a_err.mean()) < 0.15
    # the default weight (1e4, what keeps the camera landing sane) shrinks d̂ towards 0
    # (measured 0.21) but the state still carries the acceleration (error −0.11 m/s²)
    d_def, a_def = _constant_jerk_run(AISEConfig())
    assert 0.1 < d_def.mean() < d_hat.mean()
    assert abs(a_def.mean()) < 0.15
    d_off, _ = _constant_jerk_run(AISEConfig(input_estimation=False))
    assert np.all(d_off == 0.0)


def test_that_aise_tracks_a_constant_velocity_without_lag_or_acceleration():
    est = AISE(AISEConfig())
    rng = np.random.default_rng(8)
    v = np.array([0.8, -0.5, 0.1])
    ep, ev, ea = [], [], []
    for k in range(900):
        t = k / 30
        est.update(TargetMeasurement(t_meas_s=t, p_enu_m=v * t + rng.normal(0.0, 0.005, 3)))
        if t > 5.0:
            e = est.estimate(t)
            ep.append(e.p_enu_m - v * t)
            ev.append(e.v_enu_m_s - v)
            ea.append(e.a_enu_m_s2)
    assert np.all(np.abs(np.mean(ep, axis=0)) < 1.0e-3)
    assert np.all(np.abs(np.mean(ev, axis=0)) < 0.01)
    # The RCIE input estimate makes a noisy acceleration (σ ≈ 0.5 m/s² here, 0.07 without
    # it) but an unbiased one; the mean of 750 correlated samples stays well inside 0.15.
    assert np.all(np.abs(np.mean(ea, axis=0)) < 0.15)


def test_that_accel_feedforward_is_a_config_switch():
    assert AISEConfig().accel_feedforward is True
    assert build(AISEConfig, {"accel_feedforward": False}).accel_feedforward is False


@pytest.mark.parametrize("table, key", [
    ({"forgetting": 1.5}, "forgetting"),
    ({"n_e": 2.5}, "n_e"),
    ({"input_estimation": "yes"}, "input_estimation"),
    ({"lambda": 0.99}, "lambda"),
])
def test_that_bad_aise_config_names_the_key(table, key):
    with pytest.raises(ConfigError) as exc:
        build(AISEConfig, table, source="est.toml")
    assert key in str(exc.value) and "est.toml" in str(exc.value)


@pytest.mark.parametrize("n", [1, 3, 5])
def test_that_the_small_spd_solver_matches_numpy(n):
    from aaal_flight.estimation.aise import _solve

    rng = np.random.default_rng(n)
    a = rng.normal(size=(n, n))
    m = a @ a.T + n * np.eye(n)
    g = rng.normal(size=n)
    np.testing.assert_allclose(_solve(m.tolist(), g.tolist()), np.linalg.solve(m, g),
                               rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dt", [1 / 30, 1 / 120, 0.07])
def test_that_the_markov_parameters_are_those_of_the_closed_loop_estimator(dt):
    # G_f's H_i = C Ā^(i−1) B with Ā = A(I − K C) (Ansari & Bernstein), not C A^(i−1) B.
    # (The open-loop A changes the circle figures by less than their seed-to-seed spread
    # at the default r_d, so only this test sees it; docs/testing.md.)
    from aaal_flight.estimation.aise import markov_parameters

    a = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    b = np.array([dt ** 3 / 6, dt * dt / 2, dt])
    k = np.array([0.6, 4.0 / dt * 0.3, 0.2 / dt ** 2])
    c = np.array([1.0, 0.0, 0.0])
    a_bar = a @ (np.eye(3) - np.outer(k, c))
    expected = [c @ np.linalg.matrix_power(a_bar, i) @ b for i in range(6)]
    got = markov_parameters(dt, tuple(b), tuple(k), 6)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-18)


def test_that_the_estimate_is_propagated_with_the_jerk_held():
    # eq. (20) between measurements: p + τv + τ²a/2 + τ³d/6, v + τa + τ²d/2, a + τd
    est = AISE(AISEConfig(r_d=1.0))
    rng = np.random.default_rng(2)
    for k in range(120):
        t = k / 30
        est.update(TargetMeasurement(t_meas_s=t, p_enu_m=np.array([0.3 * t ** 3, t, 0.0])
                                     + rng.normal(0.0, 0.005, 3)))
    e0, d = est.estimate(t), est.jerk_estimate_m_s3
    assert np.abs(d).max() > 0.01  # the input estimate is in play
    tau = 0.08
    e = est.estimate(t + tau)
    assert e.t_s == t + tau
    np.testing.assert_allclose(e.p_enu_m, e0.p_enu_m + tau * e0.v_enu_m_s
                               + tau ** 2 / 2 * e0.a_enu_m_s2 + tau ** 3 / 6 * d, atol=1e-12)
    np.testing.assert_allclose(e.v_enu_m_s, e0.v_enu_m_s + tau * e0.a_enu_m_s2
                               + tau ** 2 / 2 * d, atol=1e-12)
    np.testing.assert_allclose(e.a_enu_m_s2, e0.a_enu_m_s2 + tau * d, atol=1e-12)


def test_that_aise_starts_at_rest_and_counts_duplicates_and_out_of_order():
    est = AISE(AISEConfig())
    assert est.estimate(0.0) is None and est.n_updates == 0
    y = np.array([1.0, -2.0, 3.5])
    est.update(TargetMeasurement(t_meas_s=2.0, p_enu_m=y))
    e = est.estimate(2.0)
    np.testing.assert_array_equal(e.p_enu_m, y)
    assert not e.v_enu_m_s.any() and not e.a_enu_m_s2.any() and est.n_updates == 1
    est.update(TargetMeasurement(t_meas_s=2.0, p_enu_m=y + 0.01))  # same time: fused
    assert est.n_updates == 2 and np.all(np.isfinite(est.estimate(2.0).p_enu_m))
    for t in (1.0, 1.5):
        est.update(TargetMeasurement(t_meas_s=t, p_enu_m=y))
    assert est.n_updates == 2 and est.dropped_out_of_order == 2
    assert not est.jerk_estimate_m_s3.any()  # no new sample, no regression step
