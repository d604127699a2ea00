"""AHC (eqs. 31–32): Sylvester parametrisation, exact η step, convergence for an unknown ω in
[0.3, 3] rad/s, bounded command, θ̂ bounded under adversarial inputs, anti-windup."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from aaal_flight.core.ahc import AHC, AHCConfig, observer_pair, theta_for_omega
from aaal_flight.core.velocity_layer import VelocityLayer, VelocityLayerConfig
from mocap.base.tomlconf import ConfigError, build
from tests.aaal_flight.core.compensator_loop import disturbance, simulate
from tests.conftest import examples

VELOCITY = VelocityLayer(VelocityLayerConfig(k_v_per_s=(3.0, 3.0, 3.0)))  # the REF loop's γ_v

ZERO3 = np.zeros(3)
# The algorithm's reference design on the simple loop of compensator_loop (k_v 3, p 2:
# docs/compensators.md §4); the shipped gains are designed for the PX4 plant (docs/control.md
# §10) and are checked on it by the closed-loop tests.
REF = {"observer_pole_rad_s": 2.0, "feedthrough": 1.0}  # eq. (32) as printed
T_END_S = 60.0
# Convergence criterion: RMS of e_v over the last 10 s ≤ 1 % of the amplitude and ≤ ¼ of the
# RMS over the first 10 s. Command bound: peak |â_d| ≤ 2.5 (A + |c|).
RMS_LAST_MAX = 0.01
PEAK_A_D_HAT_MAX = 2.5
# |ω̂ − ω| ≤ this × the step (rad/s per s of step): the sampled loop's first-order bias
OMEGA_BIAS_PER_S = 8.0


@pytest.mark.parametrize("p", [1.0, 2.0, 4.0])
@pytest.mark.parametrize("omega", [0.3, 1.0, 3.0])
def test_that_the_sylvester_solution_gives_the_closed_form_theta(p, omega):
    a_o, b_o = observer_pair(p)
    assert np.all(np.linalg.eigvals(a_o).real < 0.0)
    theta = theta_for_omega(omega, a_o, b_o)
    np.testing.assert_allclose(theta, [p ** 3, 3 * p ** 2 - omega ** 2, 3 * p], rtol=1e-9)
    # θᵀ(sI − A_o)⁻¹b_o = 1 at s = 0 and s = jω: the model reproduces a constant and the harmonic
    for s in (0.0, 1j * omega):
        f = np.linalg.solve(s * np.eye(3) - a_o, b_o)
        assert theta @ f == pytest.approx(1.0, abs=1e-9)


def test_that_one_step_of_eta_equals_the_matrix_exponential_with_zero_order_hold():
    cfg = AHCConfig(**REF, k_c_per_s2=0.0, anti_windup=False)  # θ̂ frozen: η is a linear system
    a_o, b_o = observer_pair(cfg.observer_pole_rad_s)
    rng = np.random.default_rng(5)
    comp = AHC(cfg, VELOCITY)
    comp.estimate(ZERO3)  # consume the start-up initialisation (ζ̂ = 0)
    for dt in rng.uniform(0.001, 0.05, size=5):
        eta0 = rng.normal(size=(3, 3))
        e = rng.normal(size=3) * 0.1  # inside σ_M's linear range
        a_hat = rng.normal(size=3)
        comp.eta = eta0.copy()
        comp.a_d_hat = a_hat.copy()
        comp.advance(dt, e, ZERO3)
        u = -VELOCITY.k_v_per_s * e - a_hat
        # η̇ = A_o η + A_o b_o e − b_o u, inputs held over dt
        aug = np.zeros((5, 5))
        aug[:3, :3] = a_o
        aug[:3, 3] = a_o @ b_o
        aug[:3, 4] = -b_o
        big = scipy.linalg.expm(aug * dt)
        expected = big[:3, :3] @ eta0 + np.outer(big[:3, 3], e) + np.outer(big[:3, 4], u)
        np.testing.assert_allclose(comp.eta, expected, atol=1e-12)


def _check_convergence(omega, amp, const, phase, tau_s, k_v_per_s=3.0):
    comp = AHC(AHCConfig(**REF), VELOCITY)
    dist = disturbance(const=const, amp=amp, omega=omega, phase=phase)
    run = simulate(comp, dist, T_END_S, tau_s=tau_s, k_v_per_s=k_v_per_s)
    amp = np.asarray(amp, dtype=float)
    first = run.rms(0.0, 10.0)
    last = run.rms(T_END_S - 10.0, T_END_S)
    assert np.all(last <= RMS_LAST_MAX * amp), (last / amp, omega)
    assert np.all(last <= 0.25 * first), (last, first, omega)
    peak = np.abs(run.a_d_hat).max(axis=0)
    assert np.all(peak <= PEAK_A_D_HAT_MAX * (amp + np.abs(const))), (peak, omega)
    return comp


@pytest.mark.parametrize("tau_s", [0.0, 0.1])
@pytest.mark.parametrize("omegas", [(0.3, 0.5, 0.8), (1.2, 2.0, 3.0)])
def test_that_an_unknown_frequency_is_learned_on_a_grid(omegas, tau_s):
    omega = np.array(omegas)
    # a carrier on a 1 m circle: amplitude Rω² (floored so the slow ones still push), and
    # constants from wind and hover-thrust mismatch
    comp = _check_convergence(omega, np.maximum(omega ** 2, 0.3), [0.4, -0.3, 0.8],
                              [0.0, 1.0, 2.0], tau_s)
    # the frequency the internal model settled on: the sampled loop's bias, ≤ 0.08 rad/s at
    # 100 Hz (measured 0.071 at 0.3 rad/s, ≤ 0.04 elsewhere); it is first order in the
    # step (next test)
    np.testing.assert_allclose(comp.omega_hat_rad_s, omega, atol=OMEGA_BIAS_PER_S * 0.01)


def test_that_the_frequency_estimate_error_is_the_sampling_s_first_order_bias():
    # Halving the step halves the error of ω̂ (measured ratio 0.46–0.50): it is the
    # sampled-data offset of the exact internal model, not a bias of the law.
    omega = np.array([0.3, 0.8, 3.0])
    dist = disturbance(const=[0.4, -0.3, 0.8], amp=np.maximum(omega ** 2, 0.3), omega=omega,
                       phase=[0.0, 1.0, 2.0])
    err = {}
    for dt in (0.01, 0.005):
        comp = AHC(AHCConfig(), VELOCITY)
        simulate(comp, dist, T_END_S, tau_s=0.0, dt_s=dt)
        err[dt] = np.abs(comp.omega_hat_rad_s - omega)
        assert np.all(err[dt] <= OMEGA_BIAS_PER_S * dt), (dt, err[dt])
    np.testing.assert_allclose(err[0.005] / err[0.01], 0.5, atol=0.1)


@settings(max_examples=8, deadline=None, derandomize=True)
@given(omega=st.lists(st.floats(0.3, 3.0), min_size=3, max_size=3),
       amp_scale=st.floats(0.1, 1.0), const=st.floats(-1.0, 1.0),
       phase=st.floats(0.0, 2 * math.pi), lag=st.booleans())
def test_that_an_unknown_frequency_anywhere_in_the_band_is_learned(omega, amp_scale, const,
                                                                  phase, lag):
    omega = np.array(omega)
    amp = amp_scale * np.maximum(omega ** 2, 0.5)
    _check_convergence(omega, amp, [const, -const, 0.5 * const], [phase, 2 * phase, 0.0],
                       0.1 if lag else 0.0)


@pytest.mark.parametrize("k_v_per_s", [1.5, 5.0])
def test_that_a_controller_gain_other_than_the_modelled_one_still_converges(k_v_per_s):
    # The AHC models γ_v with the default k_v = 3 1/s; the loop's gain differs (the mismatch only
    # enters through e_v, which vanishes at the equilibrium).
    omega = np.array([0.3, 1.2, 3.0])
    _check_convergence(omega, np.maximum(omega ** 2, 0.3), [0.4, -0.3, 0.8], [0.0, 1.0, 2.0],
                       0.1, k_v_per_s)


def test_that_a_large_initial_error_does_not_kick_the_command():
    # The follower starts 2 m/s off its velocity reference with no disturbance: the model must
    # not read that error as one (η = 0 would give â_d = θ₂ ẽ_v = 3p · 2 = 12 m/s² at once).
    comp = AHC(AHCConfig(**REF), VELOCITY)
    e = np.full(3, 2.0)
    peak = 0.0
    e_prev = e
    for k in range(500):  # the nominal loop ė = −σ_M(k_v e) − â_d, 5 s at 100 Hz
        if k:
            comp.advance(0.01, e_prev, ZERO3)
        a = comp.estimate(e)
        peak = max(peak, np.abs(a).max())
        e_prev = e
        e = e + 0.01 * (-np.clip(3.0 * e, -8.0, 8.0) - a)
    assert peak <= 0.05 * 3.0 * 2.0  # ≤ 5 % of the proportional command k_v e_0
    assert np.abs(e).max() <= 1e-3


def test_that_a_constant_disturbance_is_integrated_out():
    const = np.array([0.8, -0.5, 1.2])
    run = simulate(AHC(AHCConfig(**REF), VELOCITY), disturbance(const=const), 30.0)
    assert run.peak(0.0, 2.0).min() > 0.01
    assert run.peak(20.0, 30.0).max() <= 1e-3 * np.abs(const).max()
    np.testing.assert_allclose(run.a_d_hat[-1], const, atol=1e-3)


@settings(max_examples=examples(200), deadline=None)
@given(steps=st.lists(st.tuples(st.floats(1e-4, 0.1),
                                st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
                                st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3)),
                      min_size=1, max_size=60))
def test_that_theta_hat_stays_in_its_box_under_adversarial_inputs(steps):
    comp = AHC(AHCConfig(**REF), VELOCITY)
    lo, hi = comp._theta_lo, comp._theta_hi
    for dt, e, x in steps:
        e = np.array(e)
        comp.advance(dt, e, np.array(x))
        a = comp.estimate(e)
        assert np.all(np.isfinite(a))
        assert np.all(comp.theta_hat >= lo) and np.all(comp.theta_hat <= hi)
    w = comp.omega_hat_rad_s
    cfg = comp.cfg
    assert np.all(w >= cfg.omega_min_rad_s - 1e-9) and np.all(w <= cfg.omega_max_rad_s + 1e-9)


def _saturating_run(anti_windup: bool, low_limit_m_s2: float = 1.0):
    dist = disturbance(const=[0.5, 0.0, 0.3], amp=2.0, omega=[0.8, 1.5, 2.5], phase=[0, 1, 2])
    comp = AHC(AHCConfig(**REF, anti_windup=anti_windup), VELOCITY)
    # The tilt limiter clamps the command to ±1 m/s² for 4 s, while the IM is still learning.
    return simulate(comp, dist, 70.0,
                    u_max=lambda t: low_limit_m_s2 if 30.0 <= t < 34.0 else 11.7)


def test_that_anti_windup_keeps_the_ahc_bounded_and_recovering():
    run = _saturating_run(anti_windup=True)
    assert run.saturated[run.window(30.0, 34.0)].any(axis=0).all()
    amp_const = 2.0 + np.array([0.5, 0.0, 0.3])
    assert np.all(np.abs(run.a_d_hat).max(axis=0) <= PEAK_A_D_HAT_MAX * amp_const)
    assert run.rms(55.0, 70.0).max() <= RMS_LAST_MAX * 2.0  # recovered


def test_that_without_anti_windup_the_same_saturation_is_much_worse():
    run_aw = _saturating_run(anti_windup=True)
    run_no = _saturating_run(anti_windup=False)
    assert np.abs(run_no.a_d_hat).max() >= 10.0 * np.abs(run_aw.a_d_hat).max()
    assert run_no.rms(55.0, 70.0).max() >= 10.0 * run_aw.rms(55.0, 70.0).max()


def test_that_reset_returns_to_the_initial_state():
    comp = AHC(AHCConfig(**REF), VELOCITY)
    theta0 = comp.theta_hat.copy()
    for _ in range(100):
        comp.advance(0.01, np.full(3, 0.2), np.full(3, 0.5))
        comp.estimate(np.full(3, 0.2))
    assert not np.array_equal(comp.theta_hat, theta0)
    comp.reset()
    np.testing.assert_array_equal(comp.theta_hat, theta0)
    assert not comp.eta.any() and not comp.e_aw.any()
    np.testing.assert_allclose(comp.omega_hat_rad_s, comp.cfg.omega_init_rad_s)


def test_that_one_adaptation_step_is_the_normalised_gradient_of_eq_31():
    # θ̂ᵢ += dt·k_c·ζ̂ᵢ·ẽ_v / (εᵢ² + Pᵢ) with εᵢ = ε₁·pⁱ⁻¹ (then the box), and the power
    # Pᵢ += (1 − e^(−dt/T_P))(ζ̂ᵢ² − Pᵢ), with ζ̂ = η + b_o ẽ_v taken before the step
    cfg = AHCConfig(**REF, anti_windup=False)
    comp = AHC(cfg, VELOCITY)
    comp.estimate(ZERO3)  # consume the start-up initialisation
    p, dt = cfg.observer_pole_rad_s, 0.01
    comp.eta = np.array([[1e-4, -2e-4, 3e-4], [2e-4, 1e-4, -1e-4], [-1e-4, 3e-4, 2e-4]])
    comp.power = np.array([[0.0, 1e-8, 4e-8], [0.0, 2e-8, 1e-7], [0.0, 1e-8, 3e-8]])
    theta0 = comp.theta_hat.copy()
    e = np.array([1e-4, -2e-4, 5e-5])
    zeta = comp.eta.copy()
    zeta[-1] += e
    comp.advance(dt, e, ZERO3)
    eps2 = (cfg.zeta_floor_m * p ** np.arange(3)) ** 2
    step = dt * cfg.k_c_per_s2 * zeta * e / (eps2[:, None] + np.array(
        [[0.0, 1e-8, 4e-8], [0.0, 2e-8, 1e-7], [0.0, 1e-8, 3e-8]]))
    expected = np.clip(theta0 + step, comp._theta_lo, comp._theta_hi)
    assert np.abs(expected[1:] - theta0[1:]).max() > 1e-6  # the step shows, inside the box
    np.testing.assert_allclose(comp.theta_hat, expected, rtol=1e-12, atol=1e-15)
    k_pow = -math.expm1(-dt / cfg.power_tau_s)
    p0 = np.array([[0.0, 1e-8, 4e-8], [0.0, 2e-8, 1e-7], [0.0, 1e-8, 3e-8]])
    np.testing.assert_allclose(comp.power, p0 + k_pow * (zeta ** 2 - p0), rtol=1e-12)


def test_that_omega_init_may_sit_on_either_end_of_its_band():
    assert AHCConfig(omega_init_rad_s=0.2).omega_init_rad_s == 0.2  # omega_min
    assert AHCConfig(omega_init_rad_s=4.0).omega_init_rad_s == 4.0  # omega_max
    with pytest.raises(ValueError, match="omega_min_rad_s <= omega_init_rad_s"):
        AHCConfig(omega_init_rad_s=4.5)


def test_that_state_names_the_model_as_copies():
    comp = AHC(AHCConfig(**REF), VELOCITY)
    comp.advance(0.01, np.full(3, 0.1), ZERO3)
    a = comp.estimate(np.full(3, 0.1))
    st = comp.state()
    assert set(st) == {"eta", "theta_hat", "omega_hat", "e_aw", "a_d_hat"}
    np.testing.assert_array_equal(st["a_d_hat"], a)
    assert st["a_d_hat"].dtype == float
    np.testing.assert_array_equal(st["omega_hat"], comp.omega_hat_rad_s)
    for key, live in (("eta", comp.eta), ("theta_hat", comp.theta_hat), ("e_aw", comp.e_aw)):
        np.testing.assert_array_equal(st[key], live)
        assert st[key] is not live


def test_that_the_config_loads_from_toml_and_refuses_bad_values():
    cfg = build(AHCConfig, {"observer_pole_rad_s": 3.0, "omega_max_rad_s": 5.0}, source="f.toml")
    assert cfg.observer_pole_rad_s == 3.0
    for table, key in [({"omega_init_rad_s": 6.0}, ""),
                       ({"theta2_band_below": 1.0}, "theta2_band_below"),
                       ({"observer_pole_rad_s": 0.0}, "observer_pole_rad_s"),
                       ({"k_c": 1.0}, "k_c")]:
        with pytest.raises(ConfigError) as exc:
            build(AHCConfig, table, source="f.toml")
        assert exc.value.source == "f.toml" and exc.value.key == key


@pytest.mark.parametrize("feedthrough", [0.0, 0.5])
def test_that_dropping_the_direct_term_keeps_the_internal_model(feedthrough):
    # â_d = θ̂ᵀη + f θ̂₂ẽ_v (docs/control.md §10): the observer models the â_d applied, so the
    # loop keeps its poles at 0 and ±jω and the frequency is still learned, on the lagged loop
    # too, with the shipped p (0.5). The share dropped, (1 − f)·3p, must stay well under k_v:
    # it is taken from the model's velocity gain (p 1, f 0.25 on this loop diverges at 3 rad/s).
    omega = np.array([0.5, 1.2, 3.0])
    comp = AHC(AHCConfig(feedthrough=feedthrough), VELOCITY)
    dist = disturbance(const=[0.4, -0.3, 0.8], amp=np.maximum(omega ** 2, 0.3), omega=omega,
                       phase=[0.0, 1.0, 2.0])
    run = simulate(comp, dist, T_END_S, tau_s=0.1)
    assert np.all(run.rms(T_END_S - 10.0, T_END_S) <= RMS_LAST_MAX * np.maximum(omega ** 2, 0.3))
    np.testing.assert_allclose(comp.omega_hat_rad_s, omega, atol=OMEGA_BIAS_PER_S * 0.01)


def test_that_the_direct_term_is_the_share_of_theta2_e_v_the_config_keeps():
    e = np.array([0.1, -0.2, 0.05])
    full = AHC(AHCConfig(**REF), VELOCITY)
    half = AHC(AHCConfig(**REF | {"feedthrough": 0.5}), VELOCITY)
    for comp in (full, half):
        comp.estimate(ZERO3)  # consume the start-up initialisation (ζ̂ = 0)
        comp.eta = np.full((3, 3), 0.3)
    a_full, a_half = full.estimate(e), half.estimate(e)
    # on x and y; the vertical channel keeps the whole term
    np.testing.assert_allclose(a_full - a_half, 0.5 * full.theta_hat[-1] * e * [1, 1, 0],
                               atol=1e-12)
