"""Harmonic-target evaluation of the carrier estimators (shared by tests and bench/estimators.py).

A carrier on a circle of radius R at rate ω (world ENU, horizontal), sampled at ``rate_hz``
with white position noise; the estimator is run on the measurements and its estimate at each
measurement time is compared with the truth by least-squares fitting a sinusoid at ω to both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aaal_flight.core.types import TargetEstimate, TargetEstimator, TargetMeasurement


@dataclass(frozen=True)
class Track:
    t_s: np.ndarray  # (N,) time each measurement was taken
    p_true: np.ndarray  # (N, 3)
    v_true: np.ndarray
    a_true: np.ndarray
    p_meas: np.ndarray


def circle_track(omega_rad_s: float, radius_m: float, rate_hz: float, noise_m: float,
                 duration_s: float, rng: np.random.Generator, jitter_s: float = 0.0) -> Track:
    """Circle ``p = R [cos ωt, sin ωt, 0]`` sampled at ``rate_hz`` (± uniform jitter)."""
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    if jitter_s > 0.0:
        t = t + rng.uniform(-jitter_s, jitter_s, n)
        t.sort()
    w = omega_rad_s
    c, s, z = np.cos(w * t), np.sin(w * t), np.zeros(n)
    p = radius_m * np.stack((c, s, z), axis=1)
    v = radius_m * w * np.stack((-s, c, z), axis=1)
    a = -radius_m * w * w * np.stack((c, s, z), axis=1)
    return Track(t, p, v, a, p + rng.normal(0.0, noise_m, p.shape))


def run_estimator(est: TargetEstimator, track: Track,
                  eval_delay_s: float = 0.0) -> list[TargetEstimate]:
    """Feed every measurement; return the estimate at ``t_meas + eval_delay_s`` after each."""
    out = []
    for t, y in zip(track.t_s, track.p_meas, strict=True):
        est.update(TargetMeasurement(t_meas_s=float(t), p_enu_m=y))
        e = est.estimate(float(t) + eval_delay_s)
        assert e is not None
        out.append(e)
    return out


def phasor(t_s: np.ndarray, x: np.ndarray, omega_rad_s: float) -> complex:
    """Least-squares fit ``x ≈ Re(X e^{iωt}) + c``; returns the complex amplitude X."""
    m = np.stack((np.cos(omega_rad_s * t_s), -np.sin(omega_rad_s * t_s), np.ones_like(t_s)),
                 axis=1)
    coef, *_ = np.linalg.lstsq(m, x, rcond=None)
    return complex(coef[0], coef[1])


@dataclass(frozen=True)
class Response:
    amplitude_ratio: float  # |estimate| / |truth| at ω
    phase_lag_rad: float  # positive: the estimate lags
    lag_s: float  # phase lag / ω
    rms_error: float  # RMS of estimate − truth (both axes), after the transient


def response(t_s: np.ndarray, est: np.ndarray, truth: np.ndarray, omega_rad_s: float,
             settle_s: float) -> Response:
    """Amplitude ratio and phase lag of ``est`` vs ``truth`` (x and y of a circle averaged)."""
    keep = t_s >= t_s[0] + settle_s
    ratios, lags = [], []
    for ax in (0, 1):
        xt = phasor(t_s[keep], truth[keep, ax], omega_rad_s)
        xe = phasor(t_s[keep], est[keep, ax], omega_rad_s)
        ratios.append(abs(xe) / abs(xt))
        lags.append(-math.remainder(np.angle(xe / xt), 2 * math.pi))
    err = est[keep, :2] - truth[keep, :2]
    lag = float(np.mean(lags))
    return Response(float(np.mean(ratios)), lag, lag / omega_rad_s,
                    float(np.sqrt(np.mean(err**2))))


def harmonic_figures(make: Callable[[], TargetEstimator], omega_rad_s: float, *,
                     rate_hz: float = 30.0, noise_m: float = 0.005, radius_m: float = 1.0,
                     duration_s: float = 40.0, settle_s: float = 10.0, seed: int = 1,
                     eval_delay_s: float = 0.0) -> dict[str, Response]:
    """Responses of the velocity and acceleration estimates (and position) on a circle."""
    rng = np.random.default_rng(seed)
    tr = circle_track(omega_rad_s, radius_m, rate_hz, noise_m, duration_s, rng)
    ests = run_estimator(make(), tr, eval_delay_s)
    t = tr.t_s + eval_delay_s
    w = omega_rad_s
    truth_at = {  # truth at the evaluation time
        "p": radius_m * np.stack((np.cos(w * t), np.sin(w * t)), axis=1),
        "v": radius_m * w * np.stack((-np.sin(w * t), np.cos(w * t)), axis=1),
        "a": -radius_m * w * w * np.stack((np.cos(w * t), np.sin(w * t)), axis=1),
    }
    got = {
        "p": np.array([e.p_enu_m for e in ests]),
        "v": np.array([e.v_enu_m_s for e in ests]),
        "a": np.array([e.a_enu_m_s2 for e in ests]),
    }
    out = {}
    for key in ("p", "v", "a"):
        tru = np.concatenate((truth_at[key], np.zeros((len(t), 1))), axis=1)
        out[key] = response(t, got[key], tru, w, settle_s)
    return out


def xcorr_lag_s(dt_s: float, est: np.ndarray, truth: np.ndarray, max_lag_s: float = 0.5
                ) -> float:
    """Lag of ``est`` behind ``truth`` (s, positive: late) by cross-correlation.

    Both are sampled every ``dt_s`` (shape (N,) or (N, k): the columns' correlations are
    summed); ``max_lag_s`` must stay well below the record length. The peak is refined by a
    parabola through its neighbours (sub-sample lag).
    """
    e = np.atleast_2d(est.T).T - np.mean(est, axis=0)
    x = np.atleast_2d(truth.T).T - np.mean(truth, axis=0)
    n = len(e)
    m = int(round(max_lag_s / dt_s))
    lags = np.arange(-m, m + 1)
    # mean, not sum, over the overlap: a sum shrinks with |k| and biases the peak to 0
    c = np.array([np.mean(e[k:] * x[:n - k]) if k >= 0 else np.mean(e[:n + k] * x[-k:])
                  for k in lags])
    i = int(np.argmax(c))
    frac = 0.0
    if 0 < i < len(c) - 1:
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        frac = 0.5 * (c[i - 1] - c[i + 1]) / den if den != 0 else 0.0
    return float((lags[i] + frac) * dt_s)


def closed_loop_lag(make: Callable[[], TargetEstimator], omega_rad_s: float, *,
                    rate_hz: float = 30.0, latency_s: float = 0.05, ctrl_hz: float = 100.0,
                    noise_m: float = 0.005, radius_m: float = 1.0, duration_s: float = 30.0,
                    settle_s: float = 8.0, seed: int = 1) -> dict[str, float]:
    """What the controller sees: measurements arrive ``latency_s`` after they were taken, the
    estimate is asked at every controller tick for *now*; lag (cross-correlation) and RMS of
    the estimated vs true carrier velocity and position at that tick."""
    rng = np.random.default_rng(seed)
    tr = circle_track(omega_rad_s, radius_m, rate_hz, noise_m, duration_s, rng)
    est = make()
    n_ctrl = int(duration_s * ctrl_hz)
    k = 0
    t_ticks, v_est, p_est = [], [], []
    for j in range(n_ctrl):
        t = j / ctrl_hz
        while k < len(tr.t_s) and tr.t_s[k] + latency_s <= t + 1e-9:
            est.update(TargetMeasurement(t_meas_s=float(tr.t_s[k]), p_enu_m=tr.p_meas[k]))
            k += 1
        e = est.estimate(t)
        if e is None or t < settle_s:
            continue
        t_ticks.append(t)
        v_est.append(e.v_enu_m_s[:2])
        p_est.append(e.p_enu_m[:2])
    t = np.array(t_ticks)
    w = omega_rad_s
    v_true = radius_m * w * np.stack((-np.sin(w * t), np.cos(w * t)), axis=1)
    p_true = radius_m * np.stack((np.cos(w * t), np.sin(w * t)), axis=1)
    v_est_a, p_est_a = np.array(v_est), np.array(p_est)
    dt = 1.0 / ctrl_hz
    return {"v_lag_s": xcorr_lag_s(dt, v_est_a, v_true),
            "p_lag_s": xcorr_lag_s(dt, p_est_a, p_true),
            "v_rms_m_s": float(np.sqrt(np.mean((v_est_a - v_true) ** 2))),
            "p_rms_m": float(np.sqrt(np.mean((p_est_a - p_true) ** 2)))}
