"""Wind: a constant mean plus first-order Gauss–Markov gusts (world ENU air velocity).

The follower's drag is linear (``QuadrotorParams.drag_per_s``), so air moving at ``v_w`` pushes
it with ``f_e = m · drag_per_s · v_w`` (the drag on the air-relative velocity minus the drag
the plant already applies to the ground velocity): :func:`wind_force_enu_n`.

The gust on each axis is ``dg = −g/τ dt + σ √(2/τ) dW``, discretised exactly, so its standard
deviation is ``gust_std_m_s`` and its correlation time ``gust_tau_s`` whatever the step. The
random numbers come from the ``numpy.random.Generator`` passed in, never from a global one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mocap.base.tomlconf import bounds, positive


@dataclass(frozen=True)
class WindConfig:
    mean_enu_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std_m_s: float = field(default=0.0, metadata=bounds(0.0, 20.0))
    gust_tau_s: float = field(default=2.0, metadata=positive())


class Wind:
    """Air velocity over time; :meth:`step` advances the gust process by ``dt_s``."""

    def __init__(self, cfg: WindConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self._mean = np.array(cfg.mean_enu_m_s, dtype=float)
        self._gust = (rng.normal(0.0, cfg.gust_std_m_s, 3) if cfg.gust_std_m_s > 0.0
                      else np.zeros(3))

    @property
    def v_enu_m_s(self) -> np.ndarray:
        return self._mean + self._gust

    def step(self, dt_s: float) -> np.ndarray:
        """Advance the gusts by ``dt_s``; returns the air velocity after the step."""
        sd = self.cfg.gust_std_m_s
        if sd > 0.0:
            phi = math.exp(-dt_s / self.cfg.gust_tau_s)
            self._gust = phi * self._gust + sd * math.sqrt(1.0 - phi * phi) * \
                self._rng.standard_normal(3)
        return self.v_enu_m_s


def wind_force_enu_n(v_wind_enu_m_s: np.ndarray, mass_kg: float, drag_per_s: float) -> np.ndarray:
    """External force of the wind on a vehicle with linear drag (see the module docstring)."""
    return mass_kg * drag_per_s * np.asarray(v_wind_enu_m_s, dtype=float)
