"""Adaptive harmonic compensator (AHC), seed eqs. (31)–(32), with integral action built in.

Per axis, the disturbance ``a_d = c + A sin(ω t + φ)`` has an **unknown** ω. Everything is per
unit mass (m = 1 in eqs. 31–32; accelerations in m/s²). The loop is ``ė_v = u + a_d`` with
``u = −γ_v(e_v) − â_d`` (eq. 18 with −γ_v, γ_v = σ_M(k_v ·)).

Internal model (signs derived in docs/compensators.md §4; the seed's are those of the map
``b_o → −b_o, θ̂ → −θ̂`` with the stabilizer folded into γ_ω). The exosystem holds the constant
*and* the harmonic, so the integral action is part of the internal model (x_c ∈ R^{3+3}
instead of the seed's R^{2+2})::

    A_w = blkdiag(0, [[0, ω], [−ω, 0]]),  c_w = [1, 1, 0]ᵀ:  a_d = c_wᵀ w,  ẇ = A_w w
    A_o = companion of (s + p)³ (Hurwitz),  b_o = [0, 0, 1]ᵀ
    M A_w − A_o M = b_o c_wᵀ  (Sylvester)  ⇒  ζ = M w obeys ζ̇ = A_o ζ + b_o a_d,
    a_d = θᵀζ,  θᵀ = c_wᵀ M⁻¹ = [p³, 3p² − ω², 3p]

    ζ̂ = η + b_o ẽ_v                                  (ζ̂ = η − b_o m e_v of the seed, b_o → −b_o)
    η̇ = A_o ζ̂ − b_o u_model,  u_model = −γ_v(ẽ_v) − â_d    (31, first row)
    θ̂̇ᵢ = proj(k_c ζ̂ᵢ ẽ_v / (εᵢ² + Pᵢ)),  Ṗᵢ = (ζ̂ᵢ² − Pᵢ)/T_P  (31, second row, normalised)
    â_d = θ̂ᵀ ζ̂                                       (32)

``d/dt ζ̂ = A_o ζ̂ + b_o(ė_v − u_model)`` reconstructs ζ without differentiating e_v. In this
(companion) realisation ``1 − θᵀ(sI − A_o)⁻¹b_o = s(s² + ω²)/(s + p)³``: θ₀ = p³ is the
integral action and is the same for every ω, so it is held; θ₁ = 3p² − ω² carries ω and is
adapted in the interval ``[omega_min, omega_max]`` maps to; θ₂ = 3p is adapted in a narrow
band around it (the sampled loop's exact internal model sits slightly off the continuous θ;
adapting θ₂ lets e_v reach zero; above 3p the model's own modes would be anti-damped). The
adapted regressors ζ̂₁, ζ̂₂ carry no DC, so a constant disturbance cannot drag the frequency
estimate. θ̂ stays finite whatever e_v
does (projection on a box), and ``ω̂ = √(3p² − θ̂₁)`` is the frequency estimate.

Lyapunov argument, and what it leaves out. For a *constant* gain Γ, with
``V = ½ẽ_v² + ½θ̃ᵀΓ⁻¹θ̃`` (θ̃ = θ̂ − θ) the law gives ``V̇ = −ẽ_v γ_v(ẽ_v)`` plus terms in
ζ − ζ̂ that decay like exp(A_o t): e_v → 0 (LaSalle, persistently exciting ζ; the box
projection only removes terms that would raise V). The gain used is not constant:
``Γᵢ(t) = k_c / (εᵢ² + Pᵢ(t))``, so V̇ also holds ``½θ̃ᵀ(d/dt Γ⁻¹)θ̃ = Σᵢ θ̃ᵢ² Ṗᵢ / (2k_c)``,
which is positive while the power P rises (at the start, when the amplitude grows) and
ripples at 2ω otherwise. The argument above does not cover that term (nor the explicit
sampled step of θ̂, nor θ₂'s narrow band): it is the frozen-gain law's, valid where P changes
slowly against the adaptation; for the normalised law the convergence tests are the evidence
(tests/aaal_flight/core/test_ahc.py).

The normalisation by the running power P of ζ̂ makes the adaptation rate independent of the
disturbance amplitude; ε keeps it finite without excitation. Anti-windup: the compensator runs
on ẽ_v = e_v − e_aw of :mod:`aaal_flight.core.anti_windup`, i.e. on the unsaturated loop.

η is discretised exactly (ZOH; ``exp(A_o dt) = e^{−p dt}(I + N dt + N² dt²/2)``,
N = A_o + pI nilpotent); θ̂ and P take one explicit step (they are slow). The matrices are
cached for a repeated dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from aaal_flight.core.anti_windup import DT_SAME, SaturationErrorFilter
from aaal_flight.core.velocity_layer import VelocityLayer
from mocap.base.tomlconf import bounds, positive

N_O = 3  # order of the internal model per axis: constant + one harmonic


@dataclass(frozen=True)
class AHCConfig:
    """AHC parameters (docs/compensators.md §4 for how the defaults were chosen)."""

    observer_pole_rad_s: float = field(default=0.5, metadata=bounds(0.1, 50.0))  # p of A_o
    omega_min_rad_s: float = field(default=0.2, metadata=bounds(0.0, 50.0))
    omega_max_rad_s: float = field(default=4.0, metadata=bounds(0.0, 50.0, lo_open=True))
    omega_init_rad_s: float = field(default=1.0, metadata=bounds(0.0, 50.0))
    k_c_per_s2: float = field(default=2.0, metadata=bounds(0.0, 1000.0))  # adaptation gain
    power_tau_s: float = field(default=2.0, metadata=positive())  # T_P of the normaliser
    zeta_floor_m: float = field(default=1e-4, metadata=positive())  # ε₁; εᵢ = pⁱ⁻¹ ε₁
    # θ̂₂ ∈ 3p·[1 − below, 1 + above]: above 3p the model's own modes lose their damping, so
    # only the small sampled-data correction (≈1 % at 100 Hz) is allowed on that side.
    theta2_band_below: float = field(default=0.25, metadata=bounds(0.0, 1.0, hi_open=True))
    theta2_band_above: float = field(default=0.03, metadata=bounds(0.0, 0.2))
    # share of the model's direct term θ̂₂ẽ_v kept in â_d on x and y (docs/control.md §10):
    # 1 is the seed's eq. (32); on the PX4 plant that term is 3p of extra velocity feedback
    # where the attitude loop has eaten the phase. The vertical channel does not pass through
    # the attitude loop and keeps it whole. The observer models the â_d applied.
    feedthrough: float = field(default=0.3, metadata=bounds(0.0, 1.0))
    anti_windup: bool = True

    def __post_init__(self) -> None:
        if not self.omega_min_rad_s <= self.omega_init_rad_s <= self.omega_max_rad_s:
            raise ValueError(f"expected omega_min_rad_s <= omega_init_rad_s <= omega_max_rad_s,"
                             f" got {self.omega_min_rad_s!r}, {self.omega_init_rad_s!r}, "
                             f"{self.omega_max_rad_s!r}")


def observer_pair(p_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_o, b_o): companion form of (s + p)³ (Hurwitz, controllable)."""
    p = p_rad_s
    a_o = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-p ** 3, -3.0 * p ** 2, -3.0 * p]])
    b_o = np.array([0.0, 0.0, 1.0])
    return a_o, b_o


def theta_for_omega(omega_rad_s: float, a_o: np.ndarray, b_o: np.ndarray) -> np.ndarray:
    """θ with a_d = θᵀζ for a constant plus a harmonic at ω: ``c_wᵀ M⁻¹``, with M solving
    M A_w − A_o M = b_o c_wᵀ (scipy's ``solve_sylvester`` solves A X + X B = Q)."""
    a_w = np.zeros((N_O, N_O))
    a_w[1:, 1:] = [[0.0, omega_rad_s], [-omega_rad_s, 0.0]]
    c_w = np.array([1.0, 1.0, 0.0])
    m = scipy.linalg.solve_sylvester(-a_o, a_w, np.outer(b_o, c_w))
    return np.linalg.solve(m.T, c_w)


class AHC:
    """Adaptive harmonic compensator, eqs. (31)–(32), per axis on the 3 ENU axes.

    ``eta``, ``theta_hat`` and ``power`` have shape ``(3, 3)``: one row per component of ζ,
    one column per axis.
    """

    def __init__(self, cfg: AHCConfig, velocity: VelocityLayer) -> None:
        """``velocity``: the controller's velocity layer γ_v = σ_M(k_v e_v), which the
        compensator models (and its anti-windup filter with it)."""
        self.cfg = cfg
        self.velocity = velocity
        p = cfg.observer_pole_rad_s
        self._p = p
        self._a_o, self._b_o = observer_pair(p)
        w_lo = max(cfg.omega_min_rad_s, 1e-6)  # ω = 0 would make M singular
        th_fast = theta_for_omega(cfg.omega_max_rad_s, self._a_o, self._b_o)
        th_slow = theta_for_omega(w_lo, self._a_o, self._b_o)
        d0, d2 = p ** 3, 3.0 * p  # θ₀ and θ₂ of every ω (closed form of the Sylvester θ)
        self._theta_lo = np.array([[d0], [th_fast[1]], [d2 * (1.0 - cfg.theta2_band_below)]])
        self._theta_hi = np.array([[d0], [th_slow[1]], [d2 * (1.0 + cfg.theta2_band_above)]])
        th_init = theta_for_omega(max(cfg.omega_init_rad_s, w_lo), self._a_o, self._b_o)
        self._theta_init = np.clip(th_init, self._theta_lo[:, 0], self._theta_hi[:, 0])
        self._eps2 = np.array([[cfg.zeta_floor_m * p ** i] for i in range(N_O)]) ** 2
        self._a_o_inv = np.linalg.inv(self._a_o)
        self._feed = np.array([cfg.feedthrough, cfg.feedthrough, 1.0])
        self._k_v = velocity.k_v_per_s
        self._sat_v = velocity.sat_m_s2
        self._dt = -1.0
        self._aw = SaturationErrorFilter(velocity.k_v_per_s, velocity.sat_m_s2,
                                         cfg.anti_windup)
        self.reset()

    def reset(self) -> None:
        """Back to rest: ζ̂ = 0 at the next input, θ̂ = θ(omega_init), no excitation seen."""
        self.eta = np.zeros((N_O, 3))
        self.theta_hat = np.repeat(self._theta_init[:, None], 3, axis=1)
        self.power = np.zeros((N_O, 3))
        self.a_d_hat = np.zeros(3)
        self._aw.reset()
        self._fresh = True

    def _start(self, e: np.ndarray) -> None:
        """First input after a reset: start from ζ̂ = 0 (η = −b_o ẽ_v), not from ζ̂ = b_o ẽ_v.

        The follower starts with a large e_v that no disturbance caused; with η = 0 the model
        would read it as one and command θ₂ ẽ_v = 3p ẽ_v at once (an aggressive kick).
        """
        self.eta[-1] = -e
        self._fresh = False

    def _discretise(self, dt: float) -> None:
        p = self._p
        nil = (self._a_o + p * np.eye(N_O)) * dt
        phi = math.exp(-p * dt) * (np.eye(N_O) + nil + 0.5 * nil @ nil)
        # η̇ = A_o(η + b_o ẽ) − b_o u: with Ψ = ∫₀^dt exp(A_o s) ds = A_o⁻¹(Φ − I), the input
        # matrices are Ψ A_o b_o = (Φ − I) b_o (A_o and Φ commute) and Ψ b_o = A_o⁻¹ (Φ − I) b_o.
        g_e = phi[:, -1] - self._b_o
        self._phi = phi
        self._g_e = g_e[:, None]
        self._g_minus_u = (self._a_o_inv @ g_e)[:, None]
        self._k_pow = -math.expm1(-dt / self.cfg.power_tau_s)
        self._k_step = dt * self.cfg.k_c_per_s2
        self._dt = dt

    def advance(self, dt_s: float, e_v_m_s: np.ndarray, sat_excess_m_s2: np.ndarray) -> None:
        """Integrate over ``dt_s`` holding the previous step's e_v, excess and â_d."""
        if not dt_s > 0.0:
            return
        if abs(dt_s - self._dt) > DT_SAME * dt_s:  # t = k·dt differs from dt in the last bits
            self._discretise(dt_s)
        e = self._aw.corrected(e_v_m_s)
        if self._fresh:
            self._start(e)
        k, m = self._k_v, self._sat_v
        minus_u = np.minimum(np.maximum(k * e, -m), m) + self.a_d_hat  # −u_model
        zeta = self.eta.copy()
        zeta[-1] += e  # ζ̂ = η + b_o ẽ_v, b_o = e_3
        self.eta = self._phi @ self.eta + self._g_e * e + self._g_minus_u * minus_u
        theta = self.theta_hat + self._k_step * (zeta * e) / (self._eps2 + self.power)
        # projection on the box
        self.theta_hat = np.minimum(np.maximum(theta, self._theta_lo), self._theta_hi)
        self.power += self._k_pow * (zeta * zeta - self.power)
        self._aw.advance(dt_s, e_v_m_s, sat_excess_m_s2)

    def estimate(self, e_v_m_s: np.ndarray) -> np.ndarray:
        """â_d = θ̂ᵀζ̂ (m/s², ENU), eq. (32), with ζ̂ = η + b_o ẽ_v; of the direct term θ̂₂ẽ_v
        only the share ``feedthrough`` f is kept on x and y: â_d = θ̂ᵀη + f θ̂₂ẽ_v (f = 1 on
        z). The observer's u_model uses this â_d (the one applied): its model stays exact."""
        e = self._aw.corrected(e_v_m_s)
        if self._fresh:
            self._start(e)
        th = self.theta_hat
        a = (th * self.eta).sum(axis=0) + self._feed * th[-1] * e
        self.a_d_hat = a
        return a

    @property
    def omega_hat_rad_s(self) -> np.ndarray:
        """The frequency the internal model holds, per axis: √(3p² − θ̂₁)."""
        return np.sqrt(np.maximum(3.0 * self._p ** 2 - self.theta_hat[1], 0.0))

    @property
    def e_aw(self) -> np.ndarray:
        """The part of e_v the tilt limiter caused (anti-windup filter state)."""
        return self._aw.e_aw

    def state(self) -> dict[str, np.ndarray]:
        """η, θ̂, ω̂, e_aw and the last â_d, per axis."""
        return {"eta": self.eta.copy(), "theta_hat": self.theta_hat.copy(),
                "omega_hat": self.omega_hat_rad_s, "e_aw": self._aw.e_aw.copy(),
                "a_d_hat": self.a_d_hat.copy()}
