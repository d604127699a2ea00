"""Position layer γ_q(e_p): the saturated stabilizers of the hybrid strategy (docs/control.md §2).

The velocity reference is ``u_v = v_t − γ_q(e_p)`` so that ``ė_p = e_v − γ_q(e_p)`` (seed
eqs. 6 and 14). ``γ_q`` is designed here (the seed does not give it), in the quasi-time-optimal
spirit of Gozzini et al. (IEEE L-CSS 2020): saturate the relative speed at levels that depend on
the mode, so the follower closes at the largest safe speed and descends only inside a funnel.

Planar part (both modes), with ρ = ‖e_p⊥‖ and the norm saturation σ_V(x) = x·min(1, V/‖x‖)::

    γ⊥ = σ_{V_q}(k_h e_p⊥)

Vertical part::

    q = 0:  γ_3 = σ_{W_0}(k_z (e_p3 − h_sync))                     hold h_sync above the pad
    q = 1:  γ_3 = s · max(σ_{W_1}(k_z (e_p3 + h_aim)), 0) + (1 − s) · c    descend inside the funnel
            s = clip(2 (1 − ρ / r_f(e_p3)), 0, 1)
            r_f = r_touch + (r_in − r_touch) · clip(e_p3 / h_funnel, 0, 1)
            c = σ_{W_1}(k_climb (e_p3 − h_a)) for 0 ≤ e_p3 < h_a, else 0      climb back to h_a

``h_aim`` puts the aim point below the pad so the closing speed at touchdown is
min(W_1, k_z (h_a + h_aim)) instead of decaying to zero; ``s`` stops the descent when the
planar error leaves the funnel, whose radius shrinks to ``r_touch`` at the pad. Above h_a it
only stops; below h_a, where the logic commits the touchdown (within its touchdown radius,
:mod:`aaal_flight.core.hybrid_logic`), ``c`` lifts a follower that sank there off centre back
toward h_a while it recentres: without it a vehicle heavier than the controller believes
(+25 % mass, SHC at 1 rad/s) kept sinking 0.16 m/s onto the pad 0.13 m off, the touchdown
never committed. The Jacobian ``D = ∂γ/∂e_p`` (for the term ``D_ep γ_q (e_v − γ_q)`` of
eq. 18) is analytic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mocap.base.tomlconf import bounds, positive


@dataclass(frozen=True)
class PositionLayerConfig:
    k_h_per_s: float = field(default=1.5, metadata=positive())
    k_z_per_s: float = field(default=1.5, metadata=positive())
    v_sync_max_m_s: float = field(default=2.5, metadata=positive())
    v_approach_max_m_s: float = field(default=1.0, metadata=positive())
    w_sync_max_m_s: float = field(default=1.0, metadata=positive())
    w_descent_max_m_s: float = field(default=0.4, metadata=bounds(0.05, 3.0))
    h_sync_m: float = field(default=0.8, metadata=bounds(0.2, 10.0))
    h_aim_m: float = field(default=0.3, metadata=bounds(0.0, 2.0))
    r_touch_m: float = field(default=0.08, metadata=positive())
    h_funnel_m: float = field(default=0.8, metadata=positive())
    k_climb_per_s: float = field(default=4.0, metadata=positive())  # c: back up to h_a


def funnel_radius_m(cfg: PositionLayerConfig, e_p3_m: float, r_in_m: float) -> float:
    """r_f(e_p3): the planar error beyond which the approach stops descending."""
    frac = min(max(e_p3_m / cfg.h_funnel_m, 0.0), 1.0)
    return cfg.r_touch_m + (r_in_m - cfg.r_touch_m) * frac


def _sat_norm2(x: float, y: float, k: float, v_max: float) -> tuple[float, float, np.ndarray]:
    """σ_V(k·[x, y]) and its Jacobian w.r.t. [x, y]."""
    rho = math.hypot(x, y)
    if k * rho <= v_max:
        return k * x, k * y, np.array([[k, 0.0], [0.0, k]])
    c = v_max / rho
    ux, uy = x / rho, y / rho
    jac = c * np.array([[1.0 - ux * ux, -ux * uy], [-ux * uy, 1.0 - uy * uy]])
    return c * x, c * y, jac


def _sat1(x: float, k: float, w_max: float) -> tuple[float, float]:
    """σ_W(k·x) and its derivative."""
    v = k * x
    if v > w_max:
        return w_max, 0.0
    if v < -w_max:
        return -w_max, 0.0
    return v, k


def gamma_q(q: int, e_p: np.ndarray, cfg: PositionLayerConfig, r_in_m: float, h_a_m: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """γ_q(e_p) (m/s, ENU) and its Jacobian D_ep γ_q (1/s), with the logic's r_in and h_a.
    ``q = 2`` is treated as ``q = 1``."""
    ex, ey, ez = float(e_p[0]), float(e_p[1]), float(e_p[2])
    v_max = cfg.v_sync_max_m_s if q == 0 else cfg.v_approach_max_m_s
    gx, gy, jh = _sat_norm2(ex, ey, cfg.k_h_per_s, v_max)
    jac = np.zeros((3, 3))
    jac[:2, :2] = jh
    if q == 0:
        gz, dz = _sat1(ez - cfg.h_sync_m, cfg.k_z_per_s, cfg.w_sync_max_m_s)
        jac[2, 2] = dz
        return np.array([gx, gy, gz]), jac

    rho = math.hypot(ex, ey)
    r_f = funnel_radius_m(cfg, ez, r_in_m)
    dr_f = (r_in_m - cfg.r_touch_m) / cfg.h_funnel_m if 0.0 < ez < cfg.h_funnel_m else 0.0
    s_raw = 2.0 * (1.0 - rho / r_f)
    if s_raw >= 1.0:
        s, ds_drho, ds_dz = 1.0, 0.0, 0.0
    elif s_raw <= 0.0:
        s, ds_drho, ds_dz = 0.0, 0.0, 0.0
    else:
        s, ds_drho, ds_dz = s_raw, -2.0 / r_f, 2.0 * rho * dr_f / (r_f * r_f)
    w, dw = _sat1(ez + cfg.h_aim_m, cfg.k_z_per_s, cfg.w_descent_max_m_s)
    if w < 0.0:  # below the aim point: approach never climbs (into the pad from under it)
        w, dw = 0.0, 0.0
    c, dc = 0.0, 0.0  # below h_a and off the funnel: back up toward h_a
    if 0.0 <= ez < h_a_m:
        c, dc = _sat1(ez - h_a_m, cfg.k_climb_per_s, cfg.w_descent_max_m_s)
    gz = s * w + (1.0 - s) * c
    if rho > 1e-12 and ds_drho != 0.0:
        jac[2, 0] = ds_drho * (ex / rho) * (w - c)
        jac[2, 1] = ds_drho * (ey / rho) * (w - c)
    jac[2, 2] = ds_dz * (w - c) + s * dw + (1.0 - s) * dc
    return np.array([gx, gy, gz]), jac
