"""Model-recovery anti-windup filter shared by the internal-model compensators (SHC, AHC).

The attitude planner limits tilt and reports ``sat_excess = u_a,applied − u_a,wanted``. The
velocity error then obeys ``ė_v = −γ_v(e_v) − â_d + a_d + sat_excess`` with
``γ_v = σ_M(k_v ·)`` (eq. 18 with −γ_v). This filter tracks the part of e_v the limiter caused,

    ė_aw = γ_v(e_v − e_aw) − γ_v(e_v) + sat_excess,

so that ``ẽ_v = e_v − e_aw`` obeys ``d/dt ẽ_v = −γ_v(ẽ_v) − â_d + a_d`` exactly: the loop
as if nothing had been limited. A compensator fed with ẽ_v cannot wind up; e_aw decays at
k_v once the limiter lets go. Derivation: docs/compensators.md §3.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# Steps whose lengths differ by less than this fraction share cached matrices: successive
# differences of t = k·dt differ in the last bits only, and a 1e-9 relative error in dt moves
# an oscillator's phase by Ω·dt·1e-9 per step (≈ 2e-10 rad over 60 s at 3 rad/s).
DT_SAME = 1e-9


class SaturationErrorFilter:
    """``e_aw`` per ENU axis; ``k_v_per_s`` and ``sat_m_s2`` (per axis) mirror the controller's
    γ_v."""

    def __init__(self, k_v_per_s: Sequence[float], sat_m_s2: Sequence[float],
                 enabled: bool) -> None:
        self.k_v = np.array(k_v_per_s)  # per axis; the maths below makes floats of ints
        self.sat = np.array(sat_m_s2)
        self.enabled = enabled
        self.reset()

    def reset(self) -> None:
        self.e_aw = np.zeros(3)

    def corrected(self, e_v_m_s: np.ndarray) -> np.ndarray:
        """ẽ_v = e_v − e_aw: what the internal model should see."""
        return e_v_m_s - self.e_aw

    def advance(self, dt_s: float, e_v_m_s: np.ndarray, sat_excess_m_s2: np.ndarray) -> None:
        """Exponential Euler over ``dt_s`` (exact ZOH in the linear range of σ_M). At rest
        (e_aw exactly zero, nothing limited) the drive is exactly zero: the maths is skipped."""
        if not self.enabled or not (self.e_aw.any() or sat_excess_m_s2.any()):
            return
        k, m = self.k_v, self.sat
        # (1 − e^(−k dt))/k, recomputed each step: three numbers, and only while active
        b = -np.expm1(-k * dt_s) / k
        drive = (np.minimum(np.maximum(k * (e_v_m_s - self.e_aw), -m), m)
                 - np.minimum(np.maximum(k * e_v_m_s, -m), m) + sat_excess_m_s2)
        self.e_aw = self.e_aw + b * drive
        if np.abs(self.e_aw).max() < 1e-12 and not sat_excess_m_s2.any():
            self.reset()  # the limiter's effect has died out: back at rest
