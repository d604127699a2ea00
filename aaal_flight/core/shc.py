"""Standard harmonic compensator (SHC), seed eqs. (29)–(30), with anti-windup.

Per axis the internal model is an integrator plus one harmonic oscillator per known
frequency Ω_i (the carrier's ω on a circle)::

    ẋ_c = A_w x_c + K_c C_wᵀ ẽ_v          (29)
    â_d = C_w x_c + K_ω ẽ_v               (30)

    A_w = blkdiag(0, Ω_1 J, …, Ω_n J),  J = [[0, −1], [1, 0]],  C_w = [1, 1, 0, …, 1, 0]
    K_c = blkdiag(k_I, k_c1 I₂, …, k_cn I₂)

so that the transfer function from ẽ_v to â_d is ``K_ω + k_I/s + Σ k_ci s/(s² + Ω_i²)``
(infinite gain at DC and at each Ω_i: the internal-model principle drives e_v to zero for a
constant plus those sinusoids). All accelerations are per unit mass (m/s², m = 1).

Signs: the controller's loop is ``ė_v = −σ_M(k_v e_v) − â_d + a_d`` (eq. 18 with −γ_v), so a
positive a_d leaves a positive e_v and â_d must grow with e_v: every gain is positive.

**Exact discretisation** (zero-order hold on ẽ_v over the step): the rotation block is
``exp(Ω J dt) = [[cos, −sin], [sin, cos]](Ω dt)`` and its input integral
``∫₀^dt exp(Ω J s) ds [1, 0]ᵀ = [sin Ω dt, 1 − cos Ω dt]ᵀ / Ω``, so a free oscillator keeps
its amplitude for any dt (forward Euler multiplies it by ``√(1 + Ω²dt²)`` per step). The
matrices are cached and rebuilt only when dt changes.

**Anti-windup** (model recovery, :mod:`aaal_flight.core.anti_windup`):
``sat_excess = u_a,applied − u_a,wanted`` drives a copy of the velocity loop,
``ė_aw = γ_v(ẽ_v) − γ_v(ẽ_v + e_aw) + sat_excess`` with ``γ_v = σ_M(k_v ·)`` mirroring the
controller's stabilizer, and the internal model sees
``ẽ_v = e_v − e_aw``. Then ``d/dt ẽ_v = −γ_v(ẽ_v) − â_d + a_d`` exactly: the compensator
evolves as in the unsaturated loop, whatever the limiter does, so it cannot wind up; e_aw (the
error the saturation caused) decays at k_v once the limiter lets go. Derivation and gain
choice: docs/compensators.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aaal_flight.core.anti_windup import DT_SAME, SaturationErrorFilter
from aaal_flight.core.velocity_layer import VelocityLayer
from mocap.base.tomlconf import bounds


@dataclass(frozen=True)
class SHCConfig:
    """SHC parameters. Gains scale with the frequencies they serve (docs/compensators.md §2):
    ``k_I = min(k_i_max_per_s2, k_i_slope_per_s · min Ω)`` and
    ``k_ci = min(k_c_max_per_s2, k_c_slope_per_s · Ω_i)``; with no harmonic, ``k_I = k_i_max``.
    """

    omegas_rad_s: tuple[float, ...] = field(default=(1.0,), metadata=bounds(0.0, 50.0,
                                                                            lo_open=True))
    k_i_max_per_s2: float = field(default=2.0, metadata=bounds(0.0, 50.0))
    k_i_slope_per_s: float = field(default=2.0, metadata=bounds(0.0, 50.0))
    k_c_max_per_s2: float = field(default=3.0, metadata=bounds(0.0, 100.0))
    k_c_slope_per_s: float = field(default=4.0, metadata=bounds(0.0, 100.0))
    k_omega_per_s: float = field(default=0.0, metadata=bounds(0.0, 20.0))  # K_ω of eq. (30)
    anti_windup: bool = True

    def __post_init__(self) -> None:
        if len(set(self.omegas_rad_s)) != len(self.omegas_rad_s):
            raise ValueError(f"omegas_rad_s: repeated frequency in {self.omegas_rad_s!r}, "
                             "expected distinct values")

    def gains(self) -> tuple[float, tuple[float, ...]]:
        """(k_I, (k_c1, …, k_cn)) in 1/s² as used by the compensator."""
        om = self.omegas_rad_s
        k_i = self.k_i_max_per_s2 if not om else min(self.k_i_max_per_s2,
                                                    self.k_i_slope_per_s * min(om))
        k_c = tuple(min(self.k_c_max_per_s2, self.k_c_slope_per_s * w) for w in om)
        return k_i, k_c


class SHC:
    """Standard harmonic compensator, eqs. (29)–(30), per axis on the 3 ENU axes.

    State ``x_c`` has shape ``(1 + 2 n_d, 3)``: row 0 is the integrator, rows ``1+2i, 2+2i``
    the oscillator at ``Ω_i``; one column per axis.
    """

    def __init__(self, cfg: SHCConfig, velocity: VelocityLayer) -> None:
        """``velocity``: the controller's velocity layer, modelled by the anti-windup filter."""
        self.cfg = cfg
        self.velocity = velocity
        self._omegas = cfg.omegas_rad_s
        self._k_i, self._k_c = cfg.gains()
        n = self._n = 1 + 2 * len(self._omegas)
        c_w = np.zeros(n)
        c_w[0] = 1.0
        c_w[1::2] = 1.0
        self._c_w = c_w
        self._discretise(0.0)  # Φ = I, Γ = 0; the first step rebuilds them
        self._aw = SaturationErrorFilter(velocity.k_v_per_s, velocity.sat_m_s2,
                                         cfg.anti_windup)
        self.reset()

    def reset(self) -> None:
        """Zero the internal model and the anti-windup filter."""
        self.x_c = np.zeros((self._n, 3))
        self._aw.reset()
        self.a_d_hat = np.zeros(3)

    def _discretise(self, dt: float) -> None:
        """Exact ZOH discretisation of (29) for the step ``dt``."""
        n = self._n
        phi = np.eye(n)
        gam = np.zeros((n, 1))
        gam[0, 0] = self._k_i * dt
        for i, w in enumerate(self._omegas):
            kc = self._k_c[i]
            c, s = math.cos(w * dt), math.sin(w * dt)
            j = 1 + 2 * i
            phi[j:j + 2, j:j + 2] = ((c, -s), (s, c))
            gam[j, 0] = kc * s / w
            gam[j + 1, 0] = kc * (1.0 - c) / w
        self._phi, self._gam = phi, gam
        self._dt_cached = dt

    def advance(self, dt_s: float, e_v_m_s: np.ndarray, sat_excess_m_s2: np.ndarray) -> None:
        """Integrate over ``dt_s`` holding the previous step's e_v and saturation excess."""
        if not dt_s > 0.0:
            return
        if abs(dt_s - self._dt_cached) > DT_SAME * dt_s:  # k·dt − (k−1)·dt ≠ dt in the last bits
            self._discretise(dt_s)
        self.x_c = self._phi @ self.x_c + self._gam * self._aw.corrected(e_v_m_s)
        self._aw.advance(dt_s, e_v_m_s, sat_excess_m_s2)

    def estimate(self, e_v_m_s: np.ndarray) -> np.ndarray:
        """â_d (m/s², ENU), eq. (30), on the anti-windup-corrected current e_v."""
        a = self._c_w @ self.x_c
        if self.cfg.k_omega_per_s:
            a = a + self.cfg.k_omega_per_s * self._aw.corrected(e_v_m_s)
        self.a_d_hat = a
        return a

    @property
    def e_aw(self) -> np.ndarray:
        """The part of e_v the tilt limiter caused (anti-windup filter state)."""
        return self._aw.e_aw

    def state(self) -> dict[str, np.ndarray]:
        """``x_c`` (integrator row then oscillator pairs), ``e_aw`` and the last ``a_d_hat``."""
        return {"x_c": self.x_c.copy(), "e_aw": self.e_aw.copy(),
                "a_d_hat": self.a_d_hat.copy()}
