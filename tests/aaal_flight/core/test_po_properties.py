"""PO (eqs. 16–18) in closed loop: the Lyapunov property the law is built on, and the bound
(19) holding when the disturbance is larger than θ_M.

The loop is ``ė_v = u + a_d`` with ``u = clip(−γ_v(e_v) − â_d)`` (eq. 18 without gravity and
the position layer; the clip is a tilt limiter) integrated by forward Euler at the
compensator's own step, so that one step of the compensator is one step of its ODE and the
difference quotients are its derivatives exactly.

With ``ẽ = e_v − ê_v``, ``ã = a_d − â_d`` and ``V = ½‖e_v‖² + ½‖ẽ‖² + ½ ãᵀΓ⁻¹ã`` the law
(16)–(17) with the known saturation excess Δu fed to the observer gives, for constant a_d,
``V̇ = −e_vᵀγ_v(e_v) − ẽᵀLẽ + e_vᵀΔu`` where the projection is off, and ``≤`` where it
acts (it only removes terms that would raise V, as long as ‖a_d‖ ≤ θ_M). Each of the
factor 2 in (17), the sign of γ_v in (16) and the Δu fed to the observer is needed for it.
"""

from __future__ import annotations

import numpy as np
import pytest

from aaal_flight.core.po import POConfig, ProjectionObserver
from aaal_flight.core.velocity_layer import VelocityLayer, VelocityLayerConfig

K_V = 3.0
SAT = np.array([8.0, 8.0, 6.0])
VELOCITY = VelocityLayer(VelocityLayerConfig((K_V,) * 3, (8.0, 8.0, 6.0)))
DT = 1e-3


def gamma_v(e: np.ndarray) -> np.ndarray:
    return np.clip(K_V * e, -SAT, SAT)


def _po(cfg: POConfig | None = None) -> ProjectionObserver:
    return ProjectionObserver(cfg or POConfig(), VELOCITY)


def _lyapunov_run(a_d, e0, a0, u_lim, n_steps):
    """(worst V̇ − bound, worst |V̇ − bound| off the projection, steps saturated, steps
    projected)."""
    comp = _po()
    c = comp.cfg
    comp.a_d_hat = np.array(a0, dtype=float)
    e = np.array(e0, dtype=float)
    worst_above = -np.inf
    worst_off = 0.0
    n_sat = n_proj = 0
    for k in range(n_steps):
        u_max = u_lim if 300 <= k < 900 else np.inf  # the tilt limiter bites for 0.6 s
        a_hat = comp.estimate(e).copy()
        e_hat = comp.e_v_hat.copy()
        u_wanted = -gamma_v(e) - a_hat
        u = np.clip(u_wanted, -u_max, u_max)
        excess = u - u_wanted
        e_dot = u + a_d
        comp.advance(DT, e, excess)
        e_hat_dot = (comp.e_v_hat - e_hat) / DT
        a_hat_dot = (comp.a_d_hat - a_hat) / DT
        e_t, a_t = e - e_hat, a_d - a_hat
        v_dot = e @ e_dot + e_t @ (e_dot - e_hat_dot) - a_t @ (a_hat_dot / comp.gamma_per_s2)
        bound = -e @ gamma_v(e) - e_t @ (comp.l_per_s * e_t) + e @ excess
        scale = 1.0 + abs(bound) + abs(v_dot)
        worst_above = max(worst_above, (v_dot - bound) / scale)
        projected = a_hat @ a_hat > c.a_max_m_s2 ** 2
        if projected:
            n_proj += 1
        else:
            worst_off = max(worst_off, abs(v_dot - bound) / scale)
        n_sat += bool(excess.any())
        e = e + DT * e_dot
    return worst_above, worst_off, n_sat, n_proj


@pytest.mark.parametrize("seed", range(6))
def test_that_the_lyapunov_function_of_the_po_law_never_rises(seed):
    # Monte-Carlo over disturbances inside θ_M (some close to it), initial errors, initial
    # estimates on the projection's shell (so that (19) acts) and tilt limits that saturate.
    rng = np.random.default_rng(seed)
    cfg = POConfig()
    a_d = rng.normal(size=3)
    a_d *= rng.uniform(0.5, 0.95) * cfg.a_max_m_s2 / np.linalg.norm(a_d)
    a0 = rng.normal(size=3)
    a0 *= (cfg.a_max_m_s2 + rng.uniform(0.3, 1.0) * cfg.eps_m_s2) / np.linalg.norm(a0)
    e0 = rng.normal(size=3)
    u_lim = rng.uniform(0.5, 2.0)
    worst_above, worst_off, n_sat, n_proj = _lyapunov_run(a_d, e0, a0, u_lim, 3000)
    assert n_sat > 0 and n_proj > 0  # the case has power: limiter and projection both acted
    assert worst_above <= 1e-9  # V̇ ≤ −e_vᵀγ_v − ẽᵀLẽ + e_vᵀΔu at every step
    assert worst_off <= 1e-9  # and with equality where the projection is off


def test_that_a_disturbance_beyond_theta_m_leaves_the_estimate_on_the_bound():
    # ‖a_d‖ = 15 > θ_M = 12: (19) keeps ‖â_d‖ ≤ θ_M + ε at every step and the loop settles
    # with â_d on that sphere in the direction of a_d, e_v = (a_d − â_d)/k_v (bounded, UUB).
    # In a_d's direction for Γ = γI, as in the seed; the shipped Γ is diag(γ, γ, γ_z) and
    # settles elsewhere on the sphere.
    cfg = POConfig(l_z_per_s=POConfig.l_per_s, gamma_z_per_s2=POConfig.gamma_per_s2)
    bound = cfg.a_max_m_s2 + cfg.eps_m_s2
    direction = np.array([2.0, -1.0, 0.5]) / np.linalg.norm([2.0, -1.0, 0.5])
    a_d = 15.0 * direction
    comp = _po(cfg)
    e = np.zeros(3)
    dt = 0.01
    peak = 0.0
    for _ in range(3000):
        a_hat = comp.estimate(e)
        peak = max(peak, float(np.linalg.norm(a_hat)))
        e_dot = -gamma_v(e) - a_hat + a_d
        comp.advance(dt, e, np.zeros(3))
        e = e + dt * e_dot
    assert peak <= bound * (1.0 + 1e-12)
    a_hat = comp.estimate(e)
    np.testing.assert_allclose(a_hat, bound * direction, atol=1e-3)
    np.testing.assert_allclose(e, (a_d - a_hat) / K_V, atol=1e-3)
    # the observer tracks e_v with the offset its own law (16) gives: L(e_v − ê_v) = γ_v(e_v)
    np.testing.assert_allclose(e - comp.e_v_hat, gamma_v(e) / comp.l_per_s, atol=1e-3)
