"""Phase lead on the horizontal acceleration command: ``(1 + τ_lead s) / (1 + τ_lag s)``.

Between u_a (seed eq. 18) and the follower's acceleration sit PX4's attitude and rate loops,
the motors and the MAVLink and EKF delays: on the PX4 plant that path lags like a ~0.15 s delay
(docs/control.md §10). The lead gives back phase around the velocity loop's crossover (+30°
at 3 rad/s, +44° at 6.5 rad/s, 46° at most at 10 rad/s for the shipped 0.25 s / 0.04 s) so
the loop keeps a 45° phase margin at gains that track the carrier; its high-frequency gain is
τ_lead/τ_lag (6.25). Only x and y are led: the vertical
channel does not pass through the attitude loop. Pure: the step comes in with the input.
"""

from __future__ import annotations

import math

import numpy as np


class PhaseLead:
    """Per horizontal axis: ``y' = (x − y)/τ_lag`` (exact over the step), out
    ``= (τ_lead/τ_lag) x + (1 − τ_lead/τ_lag) y``; z passes unchanged."""

    def __init__(self, lead_s: float, lag_s: float) -> None:
        self.ratio = lead_s / lag_s if lead_s > 0.0 else 1.0
        self.lag_s = lag_s
        self.y: np.ndarray | None = None

    def reset(self) -> None:
        self.y = None

    def apply(self, dt_s: float, u: np.ndarray) -> np.ndarray:
        """The led command for input ``u`` (ENU, m/s²) ``dt_s`` after the previous one."""
        if self.ratio == 1.0:
            return u
        x = u[:2]
        if self.y is None:
            self.y = x.copy()  # start settled: no kick on the first step
        elif dt_s > 0.0:
            self.y = self.y + (1.0 - math.exp(-dt_s / self.lag_s)) * (x - self.y)
        out = u.copy()
        out[:2] = self.ratio * x + (1.0 - self.ratio) * self.y
        return out
