"""SHC (eqs. 29–30): exact discretisation, harmonic and constant rejection, anti-windup."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from aaal_flight.core.shc import SHC, SHCConfig
from aaal_flight.core.velocity_layer import VelocityLayer, VelocityLayerConfig
from mocap.base.tomlconf import ConfigError, build
from tests.aaal_flight.core.compensator_loop import disturbance, simulate

VELOCITY = VelocityLayer(VelocityLayerConfig(k_v_per_s=(3.0, 3.0, 3.0)))  # the REF loop's γ_v

ZERO3 = np.zeros(3)
# The algorithm's reference gains on the simple loop of compensator_loop (k_v 3:
# docs/compensators.md §2); the shipped gains are designed for the PX4 plant (docs/control.md
# §10) and are checked on it by the closed-loop tests.
REF = {"k_c_max_per_s2": 8.0, "k_omega_per_s": 1.0}


@pytest.mark.parametrize("omega", [0.3, 1.0, 3.0])
@pytest.mark.parametrize("jitter", [0.0, 0.5])
def test_that_a_free_oscillator_keeps_its_amplitude_and_phase_over_60_s(omega, jitter):
    comp = SHC(SHCConfig(**REF, omegas_rad_s=(omega,)), VELOCITY)
    comp.x_c[1, :] = 1.0  # the oscillator's first component, every axis
    rng = np.random.default_rng(7)
    t = 0.0
    while t < 60.0:
        dt = 0.01 * (1.0 + rng.uniform(-jitter, jitter))
        comp.advance(dt, ZERO3, ZERO3)
        t += dt
    z = comp.x_c[1:3, :]
    # Forward Euler would have grown it by (1 + Ω²dt²)^(N/2): ×15 at 3 rad/s.
    np.testing.assert_allclose(np.hypot(z[0], z[1]), 1.0, rtol=1e-9)
    angle = math.atan2(z[1, 0], z[0, 0])
    assert math.remainder(angle - omega * t, 2 * math.pi) == pytest.approx(0.0, abs=1e-8)


def test_that_one_step_equals_the_matrix_exponential_with_zero_order_hold():
    cfg = SHCConfig(omegas_rad_s=(0.7, 2.0), k_omega_per_s=0.5)
    k_i, k_c = cfg.gains()
    n = 5
    a_w = np.zeros((n, n))
    a_w[1:3, 1:3] = [[0.0, -0.7], [0.7, 0.0]]
    a_w[3:5, 3:5] = [[0.0, -2.0], [2.0, 0.0]]
    c_w = np.array([1.0, 1.0, 0.0, 1.0, 0.0])
    b = np.diag([k_i, k_c[0], k_c[0], k_c[1], k_c[1]]) @ c_w  # K_c C_wᵀ
    rng = np.random.default_rng(3)
    comp = SHC(cfg, VELOCITY)
    for dt in rng.uniform(0.001, 0.05, size=5):
        x0 = rng.normal(size=(n, 3))
        e = rng.normal(size=3)
        comp.x_c = x0.copy()
        comp.advance(dt, e, ZERO3)
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n] = a_w
        aug[:n, n] = b
        big = scipy.linalg.expm(aug * dt)
        expected = big[:n, :n] @ x0 + np.outer(big[:n, n], e)
        np.testing.assert_allclose(comp.x_c, expected, atol=1e-12)
        # eq. (30): â_d = C_w x_c + K_ω e_v
        np.testing.assert_allclose(comp.estimate(e), c_w @ expected + 0.5 * e, atol=1e-12)


def test_that_steps_of_nearly_equal_lengths_are_each_integrated_exactly():
    """The matrices are cached per dt; steps 5 % apart (1e-4 and 1.05e-4 s, as a jittery
    loop at a high rate gives) must each get their own: a constant ẽ_v from zero gives
    x_c = k_I e T on the integrator and k_c e [sin ΩT, 1 − cos ΩT]/Ω on the oscillator."""
    cfg = SHCConfig(**REF, omegas_rad_s=(2.0,))
    k_i, (k_c,) = cfg.gains()
    comp = SHC(cfg, VELOCITY)
    e = np.array([0.5, -1.0, 2.0])
    t = 0.0
    for dt in [1e-4, 1.05e-4] * 2000:
        comp.advance(dt, e, ZERO3)
        t += dt
    np.testing.assert_allclose(comp.x_c[0], k_i * e * t, rtol=1e-9)
    np.testing.assert_allclose(comp.x_c[1], k_c * e * math.sin(2.0 * t) / 2.0, rtol=1e-9)
    np.testing.assert_allclose(comp.x_c[2], k_c * e * (1.0 - math.cos(2.0 * t)) / 2.0,
                               rtol=1e-8)


@pytest.mark.parametrize("tau_s", [0.0, 0.1])
@pytest.mark.parametrize("omega", [0.3, 0.7, 1.5, 3.0])
def test_that_a_known_harmonic_leaves_under_one_percent_after_six_periods(omega, tau_s):
    amp = 2.0
    period = 2 * math.pi / omega
    run = simulate(SHC(SHCConfig(**REF, omegas_rad_s=(omega,)), VELOCITY),
                   disturbance(const=[0.0, 0.0, 0.5], amp=amp, omega=omega, phase=[0, 1, 2]),
                   8 * period, tau_s=tau_s)
    first = run.peak(0.0, period).max()
    residual = run.peak(6 * period, 8 * period).max()
    assert first > 0.05 * amp  # the disturbance did push the loop
    assert residual <= 0.01 * amp


def test_that_two_known_harmonics_are_rejected_together():
    omegas = (1.0, 2.0)
    dist = disturbance(amp=[1.5, 1.0, 0.0], omega=[1.0, 2.0, 1.0], phase=[0.3, 0.0, 0.0])
    run = simulate(SHC(SHCConfig(**REF, omegas_rad_s=omegas), VELOCITY), dist, 60.0, tau_s=0.1)
    assert run.peak(0.0, 10.0)[:2].min() > 0.05
    assert run.peak(45.0, 60.0).max() <= 0.01 * 1.0


@pytest.mark.parametrize("omegas", [(), (1.0,)])
def test_that_a_constant_disturbance_is_integrated_out(omegas):
    const = np.array([0.8, -0.5, 1.2])  # wind and hover-thrust mismatch
    run = simulate(SHC(SHCConfig(**REF, omegas_rad_s=omegas), VELOCITY),
                   disturbance(const=const), 40.0)
    assert run.peak(0.0, 2.0).min() > 0.05
    assert run.peak(30.0, 40.0).max() <= 1e-3 * np.abs(const).max()
    np.testing.assert_allclose(run.a_d_hat[-1], const, atol=1e-3)


def _saturating_run(anti_windup: bool, low_limit_m_s2: float = 1.0):
    dist = disturbance(const=[0.5, 0.0, 0.3], amp=4.0, omega=1.0, phase=[0, 1, 2])
    comp = SHC(SHCConfig(**REF, omegas_rad_s=(1.0,), anti_windup=anti_windup), VELOCITY)
    # The tilt limiter clamps the command to ±1 m/s² for 4 s (far below the 4.5 m/s² needed).
    run = simulate(comp, dist, 70.0,
                   u_max=lambda t: low_limit_m_s2 if 20.0 <= t < 24.0 else 11.7,
                   state_every=10)
    return run, max(np.abs(s["x_c"]).max() for s in run.states)


def test_that_anti_windup_keeps_the_internal_model_bounded_through_saturation():
    run, peak_state = _saturating_run(anti_windup=True)
    _, peak_state_free = _saturating_run(anti_windup=True, low_limit_m_s2=11.7)
    assert run.saturated[run.window(20.0, 24.0)].any(axis=0).all()
    assert np.abs(run.a_d_hat).max() <= 1.5 * np.abs(run.a_d).max()
    assert peak_state <= 1.1 * peak_state_free  # as if the limiter had never acted
    assert run.peak(55.0, 70.0).max() <= 0.01 * 4.0  # recovered


def test_that_without_anti_windup_the_same_saturation_is_worse():
    run_aw, state_aw = _saturating_run(anti_windup=True)
    run_no, state_no = _saturating_run(anti_windup=False)
    assert np.abs(run_no.a_d_hat).max() >= 2.0 * np.abs(run_aw.a_d_hat).max()
    assert state_no >= 2.0 * state_aw
    assert run_no.rms(24.0, 44.0).max() >= 2.0 * run_aw.rms(24.0, 44.0).max()


def test_that_reset_returns_to_zero():
    comp = SHC(SHCConfig(**REF), VELOCITY)
    for _ in range(50):
        comp.advance(0.01, np.ones(3), np.full(3, 0.5))
    assert np.abs(comp.estimate(np.ones(3))).max() > 0.0
    comp.reset()
    assert not comp.x_c.any() and not comp.e_aw.any()
    np.testing.assert_array_equal(comp.estimate(ZERO3), ZERO3)


def test_that_state_names_the_internal_model():
    comp = SHC(SHCConfig(**REF, omegas_rad_s=(1.0, 2.0)), VELOCITY)
    st = comp.state()
    assert st["x_c"].shape == (5, 3) and st["e_aw"].shape == (3,)
    np.testing.assert_array_equal(st["a_d_hat"], ZERO3)  # before any estimate
    comp.advance(0.01, np.ones(3), ZERO3)
    a = comp.estimate(np.ones(3))
    st = comp.state()
    np.testing.assert_array_equal(st["a_d_hat"], a)  # the last estimate, as floats
    assert st["a_d_hat"].dtype == float and st["x_c"] is not comp.x_c


def test_that_a_repeated_frequency_is_refused_with_its_name():
    with pytest.raises(ValueError) as exc:
        SHCConfig(omegas_rad_s=(1.0, 1.0))
    assert str(exc.value) == ("omegas_rad_s: repeated frequency in (1.0, 1.0), "
                              "expected distinct values")


def test_that_the_config_loads_from_toml_and_refuses_bad_values():
    cfg = build(SHCConfig, {"omegas_rad_s": [0.5, 1.5], "k_c_max_per_s2": 4.0}, source="f.toml")
    assert cfg.omegas_rad_s == (0.5, 1.5)
    assert cfg.gains() == (1.0, (2.0, 4.0))  # k_I = min(2, 2·0.5), k_c = min(4, 4·Ω)
    for table, key in [({"omegas_rad_s": [0.0]}, "omegas_rad_s[0]"),
                       ({"omegas_rad_s": [1.0, 1.0]}, ""),
                       ({"k_i_max_per_s2": -1.0}, "k_i_max_per_s2"),
                       ({"k_c": 1.0}, "k_c")]:
        with pytest.raises(ConfigError) as exc:
            build(SHCConfig, table, source="f.toml")
        assert exc.value.source == "f.toml" and exc.value.key == key
