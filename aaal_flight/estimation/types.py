"""What the estimators take and give: carrier measurements and carrier-state estimates.

All vectors are world ENU (m, m/s, m/s²); times are float seconds of the app's monotonic clock,
and a measurement carries the time it was *taken*.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class TargetMeasurement:
    """One measurement of the carrier's landing point, taken at ``t_meas_s``.

    ``p_enu_m`` is the pad position in the world frame (for a camera: the follower position at
    the image time minus the measured relative position). ``v_enu_m_s`` is given only by
    sensing that measures velocity directly (the simulator's ideal sensing).
    """

    t_meas_s: float
    p_enu_m: np.ndarray
    v_enu_m_s: np.ndarray | None = None


@dataclass(frozen=True)
class TargetEstimate:
    """Estimated carrier state at time ``t_s``; ``a_enu_m_s2`` is zero when not estimated."""

    t_s: float
    p_enu_m: np.ndarray
    v_enu_m_s: np.ndarray
    a_enu_m_s2: np.ndarray


class TargetEstimator(Protocol):
    """Carrier-state estimator (KF, AISE, ...), per axis on the world position, eqs. (20)–(27).

    ``update`` takes measurements in the order they arrive; ``estimate`` is the state
    propagated to ``t_s`` without changing the filter. Both are pure given their inputs.
    """

    def update(self, meas: TargetMeasurement) -> None: ...

    def estimate(self, t_s: float) -> TargetEstimate | None:
        """``None`` until the first measurement."""
        ...

    @property
    def converged(self) -> bool: ...
