"""Observer-based adaptive compensator with the projection operator (PO), seed eqs. (16)–(19).

Consistent signs (derivation in docs/control.md §3): with the control law
``u_a = g e3 − D_ep γ_q (e_v − γ_q) − γ_v(e_v) − â_d`` (eq. 18 with −γ_v, not +γ_v) the
velocity error obeys ``ė_v = −γ_v(e_v) + ã + Δu`` where ``ã = a_d − â_d`` and ``Δu`` is the
saturation excess of the attitude planner. The observer and the adaptation are ::

    d/dt ê_v = −γ_v(e_v) + Δu + L (e_v − ê_v)                       (16), plus the known Δu
    d/dt â_d = proj(â_d, Γ (2 e_v − ê_v))  =  proj(â_d, −Γ(ê_v − 2 e_v))       (17)

With ``V = ½‖e_v‖² + ½‖e_v − ê_v‖² + ½ ãᵀΓ⁻¹ã``, ``V̇ = −e_vᵀγ_v(e_v) − ẽᵀLẽ ≤ 0`` for constant
a_d (the projection only removes terms that would raise V), and LaSalle gives e_v → 0,
ê_v → e_v, â_d → a_d. Feeding the known Δu to the observer is the anti-windup: the observer
does not read saturation as a disturbance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aaal_flight.core.projection import projected_step
from aaal_flight.core.velocity_layer import VelocityLayer
from mocap.base.tomlconf import positive


@dataclass(frozen=True)
class POConfig:
    # L = diag(l, l, l_z), Γ = diag(γ, γ, γ_z): the horizontal gains are designed for the
    # velocity loop's margins through PX4's attitude loop (docs/control.md §10); the vertical
    # channel does not pass through it and keeps the first design, whose integral action
    # learns a 25 % thrust deficit fast enough for a gentle touchdown.
    l_per_s: float = field(default=1.0, metadata=positive())  # observer gain, x and y
    gamma_per_s2: float = field(default=3.5, metadata=positive())  # adaptation gain, x and y
    l_z_per_s: float = field(default=8.0, metadata=positive())
    gamma_z_per_s2: float = field(default=4.0, metadata=positive())
    a_max_m_s2: float = field(default=12.0, metadata=positive())  # θ_M: bound of ‖â_d‖
    eps_m_s2: float = field(default=0.5, metadata=positive())  # ε of the projection


class ProjectionObserver:
    """PO compensator on the controller's velocity layer: its γ_v is the observer's (16)."""

    def __init__(self, cfg: POConfig, velocity: VelocityLayer) -> None:
        self.cfg = cfg
        self.velocity = velocity
        self._gamma_v = velocity.gamma_v
        self.l_per_s = np.array([cfg.l_per_s, cfg.l_per_s, cfg.l_z_per_s])
        self.gamma_per_s2 = np.array([cfg.gamma_per_s2, cfg.gamma_per_s2, cfg.gamma_z_per_s2])
        self.reset()

    def reset(self) -> None:
        self.e_v_hat = np.zeros(3)
        self.a_d_hat = np.zeros(3)

    def advance(self, dt_s: float, e_v_m_s: np.ndarray, sat_excess_m_s2: np.ndarray) -> None:
        if dt_s <= 0.0:
            return
        c = self.cfg
        e_v_hat = self.e_v_hat
        y = self.gamma_per_s2 * (2.0 * e_v_m_s - e_v_hat)
        self.e_v_hat = e_v_hat + dt_s * (-self._gamma_v(e_v_m_s) + sat_excess_m_s2
                                         + self.l_per_s * (e_v_m_s - e_v_hat))
        self.a_d_hat = projected_step(self.a_d_hat, y, dt_s, c.a_max_m_s2, c.eps_m_s2)

    def estimate(self, e_v_m_s: np.ndarray) -> np.ndarray:
        return self.a_d_hat

    def state(self) -> dict[str, np.ndarray]:
        return {"e_v_hat": self.e_v_hat.copy(), "a_d_hat": self.a_d_hat.copy()}
