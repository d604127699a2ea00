"""The CA / harmonic KF (estimation/motion_kf.py) against its docstring written as matrices.

A(T) = e^(F T) of the continuous models (harmonic ȧ = −ω² v, Singer ȧ = −α a, CA α = 0), the
white-jerk Q(T) of the CA model by Van Loan's integral, the scalar update per axis, ω̂² from
the averaged ‖a‖² / ‖v‖²: step by step on an irregular stream, the filter's estimates agree
to rounding. The plain-float code of the module is an expansion of these products."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.estimation.motion_kf import (
    MotionKF,
    MotionKFConfig,
    _predict_cov,
    fit_harmonic,
    transition,
)

H = np.array([1.0, 0.0, 0.0])


def _f(omega: float, alpha: float) -> np.ndarray:
    f = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    if omega > 0.0:
        f[2, 1] = -omega * omega
    else:
        f[2, 2] = -alpha
    return f


def _a(dt: float, omega: float, alpha: float) -> np.ndarray:
    return expm(_f(omega, alpha) * dt)


def _q_white_jerk(dt: float, q: float) -> np.ndarray:
    """∫₀ᵀ e^(F₀ s) e3 q e3ᵀ e^(F₀ᵀ s) ds of the CA model (Van Loan)."""
    f0 = _f(0.0, 0.0)
    van = np.zeros((6, 6))
    van[:3, :3] = -f0
    van[:3, 3:] = q * np.outer([0, 0, 1.0], [0, 0, 1.0])
    van[3:, 3:] = f0.T
    m = expm(van * dt)
    return m[3:, 3:].T @ m[:3, 3:]


@pytest.mark.parametrize("dt", [0.033, 0.2, -0.07, 1e-6])
@pytest.mark.parametrize("omega, alpha", [(2.0, 0.0), (0.5, 0.0), (1e-3, 0.0), (0.0, 1.0),
                                          (0.0, 0.0), (0.0, 1e-3)])
def test_that_the_transition_is_the_models_matrix_exponential(dt, omega, alpha):
    a01, a02, a11, a12, a21, a22 = transition(dt, omega, alpha)
    want = _a(dt, omega, alpha)
    got = np.array([[1.0, a01, a02], [0.0, a11, a12], [0.0, a21, a22]])
    # 1e-7: (1 − cos ωT)/ω² just above the series' threshold loses ~8 digits to cancellation
    assert np.allclose(got, want, rtol=1e-7, atol=1e-15)


@pytest.mark.parametrize("dt, omega", [(0.033, 2.0), (0.4, 0.0), (0.1, 1e-5)])
def test_that_the_covariance_prediction_is_a_p_at_plus_the_white_jerk_q(dt, omega):
    rng = np.random.default_rng(3)
    m = rng.normal(size=(3, 3))
    p = m @ m.T + np.eye(3)
    a = transition(dt, omega, 0.0)
    got = _predict_cov((p[0, 0], p[0, 1], p[0, 2], p[1, 1], p[1, 2], p[2, 2]), a, 0.7, dt)
    am = _a(dt, omega, 0.0)
    want = am @ p @ am.T + _q_white_jerk(dt, 0.7)
    assert np.allclose(got, [want[0, 0], want[0, 1], want[0, 2], want[1, 1], want[1, 2],
                             want[2, 2]], rtol=1e-9, atol=1e-15)


class Reference:
    """The module docstring and the config's comments, one matrix equation per line."""

    def __init__(self, cfg: MotionKFConfig) -> None:
        self.cfg = cfg
        self.alpha = 0.0 if cfg.accel_tau_s >= 1e3 else 1.0 / cfg.accel_tau_s
        self.x: np.ndarray | None = None  # (3 axes, [p, v, a])

    def update(self, t: float, y: np.ndarray) -> None:
        c = self.cfg
        r = np.array([c.meas_noise_m, c.meas_noise_m, c.meas_noise_vertical_m]) ** 2
        if self.x is None:
            self.x = np.array([[y[i], 0.0, 0.0] for i in range(3)])
            self.p = [np.diag([r[i], c.init_vel_std_m_s**2, c.init_acc_std_m_s2**2])
                      for i in range(3)]
            self.t, self.t0, self.n = t, t, 1
            self.w2 = self.ea = self.ev = 0.0
            return
        dt = t - self.t
        if dt > 0.0:
            a = _a(dt, math.sqrt(self.w2), self.alpha)
            qm = _q_white_jerk(dt, c.jerk_noise_psd_m2_s5)
            for i in range(3):
                self.x[i] = a @ self.x[i]
                self.p[i] = a @ self.p[i] @ a.T + qm
        for i in range(3):
            s = H @ self.p[i] @ H + r[i]
            k = self.p[i] @ H / s
            self.x[i] = self.x[i] + k * (y[i] - H @ self.x[i])
            self.p[i] = (np.eye(3) - np.outer(k, H)) @ self.p[i]
        if c.model == "harmonic" and dt > 0.0:
            g = 1.0 - math.exp(-dt / c.omega_tau_s)
            young = c.omega_fast_start and t - self.t0 < c.omega_tau_s
            if young:
                g = max(g, 1.0 / self.n)
            self.ea += g * (float(np.sum(self.x[:, 2] ** 2)) - self.ea)
            self.ev += g * (float(np.sum(self.x[:, 1] ** 2)) - self.ev)
            target = (min(self.ea / self.ev, c.omega_max_rad_s**2)
                      if self.ev > c.omega_min_speed_m_s**2 else 0.0)
            self.w2 = target if young else self.w2 + g * (target - self.w2)
        self.t, self.n = t, self.n + 1

    def estimate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = math.sqrt(self.w2)
        xp = self.x @ _a(t - self.t, w, self.alpha).T
        xl = self.x @ _a(t + self.cfg.lead_s - self.t, w, self.alpha).T
        return xp[:, 0], xl[:, 1], xl[:, 2]


def _stream(seed: int):
    """A carrier on a 1.2 m circle at 1.5 rad/s heaving at 0.7 rad/s, at irregular times
    (a duplicate among them), with noise."""
    rng = np.random.default_rng(seed)
    t = 0.0
    for k in range(240):
        t += 0.0 if k == 50 else float(rng.uniform(0.01, 0.06))
        p = np.array([1.2 * math.cos(1.5 * t), 1.2 * math.sin(1.5 * t),
                      1.0 + 0.2 * math.sin(0.7 * t)]) + rng.normal(0.0, 0.004, 3)
        yield t, p


@pytest.mark.parametrize("changes", [
    {"model": "harmonic"},
    {"model": "harmonic", "omega_max_rad_s": 1.2, "init_vel_std_m_s": 1.5},  # ω̂ clipped
    {"model": "harmonic", "omega_fast_start": True, "lead_s": 0.05, "omega_tau_s": 2.0,
     "omega_fit_min_updates": 1000},  # the growing memory, without the batch fit
    {"model": "ca", "accel_tau_s": 0.5, "lead_s": 0.1},  # Singer
    {"model": "ca", "accel_tau_s": 1e4, "jerk_noise_psd_m2_s5": 3.0,
     "meas_noise_vertical_m": 0.05, "omega_fast_start": True},  # pure CA: no ω, no fit
])
def test_that_the_filter_is_its_equations_written_as_matrices(changes):
    cfg = MotionKFConfig(**changes)
    kf, ref = MotionKF(cfg), Reference(cfg)
    assert kf.estimate(0.0) is None
    for t, y in _stream(7):
        kf.update(TargetMeasurement(t, y))
        ref.update(t, y)
        for t_ask in (t, t + 0.02):
            est = kf.estimate(t_ask)
            p, v, a = ref.estimate(t_ask)
            assert est.t_s == t_ask
            assert np.allclose(est.p_enu_m, p, rtol=1e-9, atol=1e-9)
            assert np.allclose(est.v_enu_m_s, v, rtol=1e-8, atol=1e-8)
            assert np.allclose(est.a_enu_m_s2, a, rtol=1e-7, atol=1e-7)
        assert kf.omega_rad_s == pytest.approx(math.sqrt(ref.w2), rel=1e-9, abs=1e-12)
    if cfg.model == "harmonic":  # the circle's rate, or the clip
        assert kf.omega_rad_s == pytest.approx(min(1.5, cfg.omega_max_rad_s), rel=0.2)


def test_that_the_series_forms_are_the_exponential_to_their_order():
    # below ωT, αT = 1e-4 the transition is a short series (no 0/0); compared here with the
    # series of e^(FT) one order further, to rounding, where the terms kept are 1e-10 of the
    # leading one
    w, dt = 0.01, 1e-3
    x = w * dt
    a01, a02, a11, a12, a21, a22 = transition(dt, w, 0.0)
    exact_a01 = dt * (1.0 - x * x / 6.0 + x**4 / 120.0)
    exact_a11 = 1.0 - x * x / 2.0 + x**4 / 24.0
    assert a01 == pytest.approx(exact_a01, rel=1e-14, abs=0.0)
    assert a12 == pytest.approx(exact_a01, rel=1e-14, abs=0.0)
    assert a02 == pytest.approx(dt * dt * (0.5 - x * x / 24.0 + x**4 / 720.0), rel=1e-14,
                                abs=0.0)
    assert a11 == pytest.approx(exact_a11, rel=1e-14, abs=0.0)
    assert a22 == pytest.approx(exact_a11, rel=1e-14, abs=0.0)
    assert a21 == pytest.approx(-w * w * dt * (1.0 - x * x / 6.0), rel=1e-10, abs=0.0)
    alpha = 0.01
    y = alpha * dt
    a01, a02, a11, a12, a21, a22 = transition(dt, 0.0, alpha)
    assert (a01, a11, a21) == (dt, 1.0, 0.0)
    assert a02 == pytest.approx(dt * dt * (0.5 - y / 6.0 + y * y / 24.0), rel=1e-10, abs=0.0)
    assert a12 == pytest.approx(dt * (1.0 - y / 2.0 + y * y / 6.0), rel=1e-9, abs=0.0)
    assert a22 == pytest.approx(1.0 - y + y * y / 2.0, rel=1e-9, abs=0.0)


def _arc(w, r, n, span, phase=0.3):
    """n noise-free samples of a circle of radius r at ω over the last span seconds (τ ≤ 0)
    and its exact planar state (p, v, a) at τ = 0, per axis."""
    ts = np.linspace(-span, 0.0, n)
    xy = np.column_stack([r * np.cos(w * ts + phase), r * np.sin(w * ts + phase)])
    c, s = math.cos(phase), math.sin(phase)
    return ts, xy, [(r * c, -r * w * s, -r * w * w * c), (r * s, r * w * c, -r * w * w * s)]


@pytest.mark.parametrize("w, r, n, span, w_tol, state_tol", [
    (2.0, 1.0, 30, 1.0, 1e-3, 5e-3),  # ω·span = 2 > 1.2: the harmonic model's own fit
    (3.0, 0.8, 40, 0.9, 1e-3, 5e-3),
    (1.5, 1.2, 8, 0.3, 0.01, 0.03),  # a short arc: the quadratic's ‖a‖/‖v‖
    (1.5, 0.5, 8, 0.3, 0.01, 0.03),  # slower than 1 m/s
])
def test_that_the_fit_gives_the_turn_rate_and_the_state_now_of_a_circle(w, r, n, span,
                                                                        w_tol, state_tol):
    ts, xy, exact = _arc(w, r, n, span)
    fit = fit_harmonic(ts, xy, 4.0)
    assert fit is not None
    w_fit, states = fit
    assert w_fit == pytest.approx(w, rel=w_tol)
    for got, want in zip(states, exact, strict=True):
        assert np.allclose(got, want, atol=state_tol * r * max(1.0, w * w))


def test_that_the_fast_start_takes_the_fit_of_its_window_while_young():
    # noise-free circle at 30 Hz: from the omega_fit_min_updates-th update on, ω̂ and the
    # planar state are the fit's of every measurement so far (τ from the newest)
    cfg = MotionKFConfig(model="harmonic", omega_fast_start=True)
    kf = MotionKF(cfg)
    w, r = 2.0, 1.0
    times = [5.0 + k / 30.0 for k in range(12)]  # a clock not at zero at the first frame
    for k, t in enumerate(times):
        kf.update(TargetMeasurement(t, np.array([r * math.cos(w * t), r * math.sin(w * t),
                                                 1.0])))
        if k + 1 < cfg.omega_fit_min_updates:
            continue
        ts = np.array(times[:k + 1]) - t
        xy = np.column_stack([r * np.cos(w * (ts + t)), r * np.sin(w * (ts + t))])
        w_fit, states = fit_harmonic(ts, xy, cfg.omega_max_rad_s)
        assert kf.omega_rad_s == pytest.approx(w_fit, rel=1e-12)
        est = kf.estimate(t)
        for i in (0, 1):
            assert est.p_enu_m[i] == pytest.approx(states[i][0], abs=1e-12)
            assert est.v_enu_m_s[i] == pytest.approx(states[i][1], abs=1e-12)
            assert est.a_enu_m_s2[i] == pytest.approx(states[i][2], abs=1e-9)
