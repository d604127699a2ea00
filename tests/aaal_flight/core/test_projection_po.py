"""Projection operator (eq. 19) and the PO compensator (eqs. 16–17) on a double integrator."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aaal_flight.core.po import POConfig, ProjectionObserver
from aaal_flight.core.projection import proj, projected_step
from aaal_flight.core.velocity_layer import VelocityLayer, VelocityLayerConfig
from tests.conftest import examples

VELOCITY = VelocityLayer(VelocityLayerConfig((3.0,) * 3, (8.0,) * 3))  # γ_v = clip(3 e, ±8)

big = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
vec = st.tuples(big, big, big).map(np.array)


@given(vec, vec, st.floats(1e-4, 0.1), st.floats(0.1, 50.0), st.floats(0.01, 5.0))
@settings(max_examples=examples(10_000), deadline=None)
def test_that_the_estimate_never_leaves_its_bound(theta0, y, dt, theta_max, eps):
    bound = theta_max + eps
    n = np.linalg.norm(theta0)
    theta = theta0 * (bound / n) if n > bound else theta0  # start inside, anywhere
    out = projected_step(theta, y, dt, theta_max, eps)
    assert np.linalg.norm(out) <= bound * (1 + 1e-12)


unit = st.tuples(big, big, big).map(np.array).filter(lambda v: np.linalg.norm(v) > 1e-3)


@given(unit, vec, st.floats(0.1, 50.0), st.floats(0.01, 5.0))
@settings(max_examples=examples(2_000))
def test_that_on_the_outer_sphere_no_outward_component_is_left(direction, y, theta_max, eps):
    # (19) itself, without the discrete step's radial clamp: f(θ) = 1 on ‖θ‖ = θ_M + ε, so the
    # whole outward part of y is removed there and θ̇ = proj(θ, y) cannot cross that sphere.
    # (The printed denominator 2εθ_M² + ε² gives f < 1 there: the bound it keeps is
    # √((1 + 2ε)θ_M² + ε²), docs/design-notes.md.)
    theta = direction * ((theta_max + eps) / np.linalg.norm(direction))
    out = proj(theta, y, theta_max, eps)
    assert theta @ out <= 1e-9 * np.linalg.norm(theta) * (1.0 + np.linalg.norm(y))


@given(unit, vec, st.floats(0.0, 0.999), st.floats(0.1, 50.0), st.floats(0.01, 5.0))
@settings(max_examples=examples(2_000))
def test_that_inside_theta_m_the_update_is_untouched(direction, y, r, theta_max, eps):
    theta = direction * (r * theta_max / np.linalg.norm(direction))  # f(θ) ≤ 0
    assert np.array_equal(proj(theta, y, theta_max, eps), y)


def test_that_a_small_outward_push_on_the_sphere_is_removed_too():
    theta = np.array([0.0, 12.5, 0.0])  # on θ_M + ε for θ_M = 12, ε = 0.5
    out = proj(theta, np.array([0.3, 1e-3, 0.0]), 12.0, 0.5)
    np.testing.assert_allclose(out, [0.3, 0.0, 0.0], atol=1e-15)


def test_that_the_po_state_names_its_estimates_as_copies():
    comp = ProjectionObserver(POConfig(), VELOCITY)
    comp.advance(0.01, np.array([1.0, 0.0, 0.0]), np.zeros(3))
    st = comp.state()
    assert set(st) == {"e_v_hat", "a_d_hat"}
    np.testing.assert_array_equal(st["a_d_hat"], comp.a_d_hat)
    np.testing.assert_array_equal(st["e_v_hat"], comp.e_v_hat)
    assert st["a_d_hat"] is not comp.a_d_hat and st["e_v_hat"] is not comp.e_v_hat


def test_that_the_continuous_projection_alone_keeps_theta_within_theta_m_plus_eps():
    # θ̇ = proj(θ, y) with a constant outward push, integrated finely with no radial clamp:
    # θ settles on the sphere θ_M + ε (where f = 1), not beyond it.
    theta_max, eps, dt = 12.0, 0.5, 1e-4
    theta = np.array([11.0, 1.0, -2.0])
    y = np.array([40.0, 5.0, -20.0])
    peak = 0.0
    for _ in range(20_000):
        theta = theta + dt * proj(theta, y, theta_max, eps)
        peak = max(peak, float(np.linalg.norm(theta)))
    assert peak <= theta_max + eps + 1e-2
    assert np.linalg.norm(theta) == pytest.approx(theta_max + eps, abs=1e-2)


def test_that_projection_leaves_inward_updates_untouched():
    theta = np.array([12.2, 0.0, 0.0])  # beyond θ_M = 12, inside θ_M + ε
    inward = np.array([-1.0, 0.3, 0.0])
    assert np.allclose(proj(theta, inward, 12.0, 0.5), inward)
    outward = np.array([1.0, 0.0, 0.0])
    assert proj(theta, outward, 12.0, 0.5)[0] < 1.0  # outward part reduced


def _double_integrator(comp, a_d, t_end=20.0, dt=0.01, k_v=3.0):
    """ė_v = −γ_v(e_v) + a_d − â_d: the loop eq. (18) closes on the velocity error."""
    e_v = np.array([0.5, -0.3, 0.2])
    excess = np.zeros(3)
    for _ in range(int(t_end / dt)):
        a_hat = comp.estimate(e_v)
        e_v_next = e_v + dt * (-np.clip(k_v * e_v, -8, 8) + a_d - a_hat)
        comp.advance(dt, e_v, excess)
        e_v = e_v_next
    return e_v, comp.estimate(e_v)


def test_that_po_drives_e_v_to_zero_under_a_constant_disturbance():
    a_d = np.array([2.0, -1.5, 0.7])
    e_v, a_hat = _double_integrator(ProjectionObserver(POConfig(), VELOCITY), a_d)
    assert np.linalg.norm(e_v) < 1e-3
    assert np.allclose(a_hat, a_d, atol=1e-2)


def test_that_po_with_the_seed_sign_of_gamma_v_diverges():
    # eq. (18) as printed (+γ_v): the same loop runs away, which is why the sign is corrected.
    a_d = np.array([2.0, 0.0, 0.0])
    gamma_v = lambda e: np.clip(3.0 * e, -8, 8)  # noqa: E731
    comp = ProjectionObserver(POConfig(), VELOCITY)
    e_v = np.array([0.1, 0.0, 0.0])
    dt = 0.01
    for _ in range(1000):
        e_v_next = e_v + dt * (+gamma_v(e_v) + a_d - comp.estimate(e_v))
        comp.advance(dt, e_v, np.zeros(3))
        e_v = e_v_next
    assert np.linalg.norm(e_v) > 1.0
