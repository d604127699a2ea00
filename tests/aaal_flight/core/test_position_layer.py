"""Position layer γ_q(e_p): saturation levels per mode, funnel, analytic Jacobian."""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from aaal_flight.core.position_layer import PositionLayerConfig, funnel_radius_m, gamma_q
from tests.conftest import examples

CFG = PositionLayerConfig()
R_IN = 0.25
H_A = 0.15
coord = st.floats(-3.0, 3.0)


def _num_jac(q, e, h=1e-6):
    return np.column_stack([(gamma_q(q, e + h * d, CFG, R_IN, H_A)[0]
                             - gamma_q(q, e - h * d, CFG, R_IN, H_A)[0]) / (2 * h)
                            for d in np.eye(3)])


@given(st.sampled_from([0, 1]), coord, coord, st.floats(-0.5, 3.0))
@settings(max_examples=examples(500))
def test_that_the_jacobian_matches_finite_differences(q, x, y, z):
    e = np.array([x, y, z])
    num = _num_jac(q, e)
    # γ_q has kinks where a saturation engages (measure zero): skip points next to one, seen as
    # a numerical Jacobian that changes under a tiny shift
    assume(all(np.allclose(num, _num_jac(q, e + 1e-4 * d), atol=0.05)
               for d in (np.ones(3), -np.ones(3), np.array([1.0, -1.0, 0.5]))))
    _, jac = gamma_q(q, e, CFG, R_IN, H_A)
    assert np.allclose(jac, num, atol=1e-4)


@given(st.sampled_from([0, 1]), coord, coord, st.floats(-0.5, 3.0))
def test_that_speeds_stay_inside_the_mode_saturation_levels(q, x, y, z):
    g, _ = gamma_q(q, np.array([x, y, z]), CFG, R_IN, H_A)
    v_max = CFG.v_sync_max_m_s if q == 0 else CFG.v_approach_max_m_s
    w_max = CFG.w_sync_max_m_s if q == 0 else CFG.w_descent_max_m_s
    assert np.hypot(g[0], g[1]) <= v_max + 1e-9
    assert abs(g[2]) <= w_max + 1e-9


def test_that_sync_holds_the_follower_above_the_pad():
    g, _ = gamma_q(0, np.array([1.0, 0.0, CFG.h_sync_m]), CFG, R_IN, H_A)
    assert g[2] == 0.0 and g[0] > 0.0  # converges planar, holds height
    g_low, _ = gamma_q(0, np.array([0.0, 0.0, 0.2]), CFG, R_IN, H_A)
    assert g_low[2] < 0.0  # too low: climbs (u_v = v_t − γ)


def test_that_approach_descends_only_inside_the_funnel():
    centred, _ = gamma_q(1, np.array([0.0, 0.0, 0.5]), CFG, R_IN, H_A)
    assert centred[2] == CFG.w_descent_max_m_s
    high, _ = gamma_q(1, np.array([0.3, 0.0, 0.5]), CFG, R_IN, H_A)  # 0.3 m off, high up
    assert high[2] == 0.0  # stops descending, holds its height
    off, _ = gamma_q(1, np.array([0.2, 0.0, 0.1]), CFG, R_IN, H_A)  # below h_a, 0.2 m off
    assert off[2] == CFG.k_climb_per_s * (0.1 - H_A) < 0.0  # climbs back toward h_a
    # the closing speed at touchdown height is kept up by the aim point below the pad
    at_ha, _ = gamma_q(1, np.array([0.0, 0.0, 0.15]), CFG, R_IN, H_A)
    assert np.isclose(at_ha[2], min(CFG.w_descent_max_m_s, CFG.k_z_per_s * (0.15 + CFG.h_aim_m)))


@given(st.floats(0.0, 0.3), st.floats(-np.pi, np.pi), st.floats(0.0, 1.0))
@settings(max_examples=examples(500))
def test_that_the_jacobian_is_right_inside_the_funnel(rho, ang, z):
    e = np.array([rho * np.cos(ang), rho * np.sin(ang), z])
    num = _num_jac(1, e)
    assume(all(np.allclose(num, _num_jac(1, e + 1e-4 * d), atol=0.05)
               for d in (np.ones(3), -np.ones(3), np.array([1.0, -1.0, 0.5]))))
    assert np.allclose(gamma_q(1, e, CFG, R_IN, H_A)[1], num, atol=1e-4)


def test_that_the_funnel_shrinks_from_r_in_to_r_touch_and_is_clipped_outside():
    # r_touch 0.08, r_in 0.25, h_funnel 0.8: linear in between, constant beyond both ends
    assert funnel_radius_m(CFG, 0.4, R_IN) == CFG.r_touch_m + (R_IN - CFG.r_touch_m) * 0.5
    assert funnel_radius_m(CFG, 0.0, R_IN) == CFG.r_touch_m
    assert funnel_radius_m(CFG, -0.3, R_IN) == CFG.r_touch_m
    assert funnel_radius_m(CFG, CFG.h_funnel_m, R_IN) == R_IN
    assert funnel_radius_m(CFG, 2.5, R_IN) == R_IN


def test_that_the_approach_never_climbs_into_the_pad_from_below():
    g, jac = gamma_q(1, np.array([0.0, 0.0, -0.6]), CFG, R_IN, H_A)
    assert g[2] == 0.0 and np.all(jac[2] == 0.0)


def _gamma_reference(q, e):
    """γ_q written from the module docstring (no Jacobian, no shared code)."""
    def sat_norm(v, v_max):
        n = np.linalg.norm(v)
        return v if n <= v_max else v * (v_max / n)

    planar = sat_norm(CFG.k_h_per_s * e[:2], CFG.v_sync_max_m_s if q == 0
                      else CFG.v_approach_max_m_s)
    if q == 0:
        g3 = np.clip(CFG.k_z_per_s * (e[2] - CFG.h_sync_m), -CFG.w_sync_max_m_s,
                     CFG.w_sync_max_m_s)
    else:
        r_f = CFG.r_touch_m + (R_IN - CFG.r_touch_m) * np.clip(e[2] / CFG.h_funnel_m, 0, 1)
        s = np.clip(2.0 * (1.0 - np.linalg.norm(e[:2]) / r_f), 0.0, 1.0)
        w = np.clip(CFG.k_z_per_s * (e[2] + CFG.h_aim_m), -CFG.w_descent_max_m_s,
                    CFG.w_descent_max_m_s)
        c = np.clip(CFG.k_climb_per_s * (e[2] - H_A), -CFG.w_descent_max_m_s,
                    CFG.w_descent_max_m_s) if 0.0 <= e[2] < H_A else 0.0
        g3 = s * max(w, 0.0) + (1.0 - s) * c  # descends inside the funnel, else back to h_a
    return np.array([planar[0], planar[1], g3])


# a deterministic grid through the funnel (its band r_f/2 < ρ < r_f, above and below h_funnel,
# below the pad) and out to the planar saturation of both modes
GRID = [np.array([rho * np.cos(a), rho * np.sin(a), z])
        for rho in (0.0, 0.05, 0.08, 0.1, 0.13, 0.17, 0.2, 0.23, 0.3, 1.0, 2.5)
        for a in (0.3, 2.0, -2.5)
        for z in (-0.5, -0.2, -0.1, -0.05, 0.0, 0.02, 0.1, 0.14, 0.3, 0.6, 0.79, 1.0, 1.3,
                  2.0)]


def test_that_gamma_is_the_docstrings_law_on_a_grid():
    for q in (0, 1, 2):  # q = 2 is treated as q = 1
        for e in GRID:
            assert np.allclose(gamma_q(q, e, CFG, R_IN, H_A)[0], _gamma_reference(min(q, 1), e),
                               atol=1e-12), (q, e)


def test_that_the_jacobian_matches_finite_differences_on_the_grid():
    checked = 0
    for q in (0, 1):
        for e in GRID:
            num = _num_jac(q, e)
            if not all(np.allclose(num, _num_jac(q, e + 1e-4 * d), atol=0.05)
                       for d in (np.ones(3), -np.ones(3), np.array([1.0, -1.0, 0.5]))):
                continue  # next to a kink
            checked += 1
            assert np.allclose(gamma_q(q, e, CFG, R_IN, H_A)[1], num, atol=1e-4), (q, e)
    assert checked > 0.7 * 2 * len(GRID)
