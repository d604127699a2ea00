"""The velocity layer's stabilizer γ_v(e_v) = σ_M(K_v e_v), saturated per axis (seed eq. 18).

One object per controller: the controller uses it in u_a, and the compensators that model the
velocity loop (PO's observer (16), the SHC/AHC anti-windup filters) are handed the same object,
so there is no copy of its gains to keep equal.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mocap.base.tomlconf import bounds, positive


@dataclass(frozen=True)
class VelocityLayerConfig:
    """γ_v(e_v) = σ_M(K_v e_v), per axis (seed eq. 18), and the phase lead on the horizontal
    command (aaal_flight/core/lead.py; ``lead_s = 0`` turns it off). Designed for the PX4
    plant's margins: docs/control.md §10."""

    k_v_per_s: tuple[float, float, float] = field(default=(2.5, 2.5, 3.0),
                                                  metadata=positive())
    sat_m_s2: tuple[float, float, float] = field(default=(8.0, 8.0, 6.0), metadata=positive())
    lead_s: float = field(default=0.25, metadata=bounds(0.0, 2.0))
    lead_lag_s: float = field(default=0.04, metadata=bounds(0.005, 1.0))


class VelocityLayer:
    """γ_v of eq. (18) with its gains K_v (1/s) and saturation levels σ_M (m/s²), per axis."""

    def __init__(self, cfg: VelocityLayerConfig) -> None:
        self.k_v_per_s = np.array(cfg.k_v_per_s)  # per axis; K_v e_v makes floats of ints
        self.sat_m_s2 = np.array(cfg.sat_m_s2)

    def gamma_v(self, e_v: np.ndarray) -> np.ndarray:
        """γ_v(e_v) = σ_M(K_v e_v), saturated per axis (eq. 18)."""
        return np.clip(self.k_v_per_s * e_v, -self.sat_m_s2, self.sat_m_s2)
