"""The model-recovery anti-windup filter on its own: ẽ_v = e_v − e_aw is the unsaturated loop."""

from __future__ import annotations

import numpy as np

from aaal_flight.core.anti_windup import SaturationErrorFilter

K_V = np.array([2.0, 3.0, 4.0])  # 1/s, a different γ_v per axis
SAT = np.array([2.0, 2.5, 3.0])  # m/s²


def _gamma(e: np.ndarray) -> np.ndarray:
    return np.clip(K_V * e, -SAT, SAT)


def test_that_the_corrected_error_follows_the_loop_as_if_nothing_had_been_limited():
    """``ė_v = −γ_v(e_v) + a_d + sat_excess`` with the limiter capping the command at 0.4 m/s²
    for 2 s: ẽ_v = e_v − e_aw must follow ``ė = −γ_v(e) + a_d`` (the module's contract)."""
    aw = SaturationErrorFilter(K_V, SAT, enabled=True)
    dt = 1e-3
    e_v = np.zeros(3)
    e_ref = np.zeros(3)
    worst = gap = 0.0
    for k in range(8000):
        t = k * dt
        a_d = np.array([1.5, -1.0, 2.0]) * np.cos(0.7 * t + np.array([0.0, 1.0, 2.0]))
        wanted = -_gamma(e_v)
        cap = 0.4 if 1.0 <= t < 3.0 else 100.0
        applied = np.clip(wanted, -cap, cap)
        aw.advance(dt, e_v, applied - wanted)
        e_v = e_v + dt * (applied + a_d)
        e_ref = e_ref + dt * (-_gamma(e_ref) + a_d)
        worst = max(worst, np.abs(aw.corrected(e_v) - e_ref).max())
        gap = max(gap, np.abs(e_v - e_ref).max())
    assert gap > 0.3  # the limiter did move the loop
    assert worst < 0.01  # Euler's O(dt) against the filter's exponential Euler


def test_that_a_step_in_the_linear_range_is_the_exact_zero_order_hold():
    """Linear range, e_v = 0: ė_aw = −k e_aw + s, so over any step
    e_aw ← e^(−k dt) e_aw + (1 − e^(−k dt))/k · s, for irregular and for long steps."""
    aw = SaturationErrorFilter(K_V, SAT, enabled=True)
    rng = np.random.default_rng(5)
    expected = np.zeros(3)
    for dt in [1.0, 1e-4, 1.05e-4, 1e-4, 1.05e-4, *rng.uniform(1e-3, 0.05, size=20)]:
        s = rng.uniform(-0.2, 0.2, size=3)
        aw.advance(dt, np.zeros(3), s)
        decay = np.exp(-K_V * dt)
        expected = decay * expected + (1.0 - decay) / K_V * s
        np.testing.assert_allclose(aw.e_aw, expected, rtol=1e-12, atol=1e-15)


def test_that_once_the_limiter_lets_go_the_filter_returns_exactly_to_rest():
    aw = SaturationErrorFilter(K_V, SAT, enabled=True)
    for _ in range(100):
        aw.advance(0.01, np.ones(3), np.full(3, -0.5))
    assert np.abs(aw.e_aw).min() > 0.01
    for _ in range(6000):  # 60 s at k_v ≥ 2: e^(−120), then exactly zero
        aw.advance(0.01, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(aw.e_aw, np.zeros(3))
    e = np.array([0.3, -0.2, 0.1])
    np.testing.assert_array_equal(aw.corrected(e), e)


def test_that_a_disabled_filter_never_corrects():
    aw = SaturationErrorFilter(K_V, SAT, enabled=False)
    for _ in range(100):
        aw.advance(0.01, np.ones(3), np.full(3, -0.5))
    np.testing.assert_array_equal(aw.e_aw, np.zeros(3))
    e = np.array([0.3, -0.2, 0.1])
    np.testing.assert_array_equal(aw.corrected(e), e)
