"""Pass-through "estimator" for the simulator's ideal sensing (no filtering).

It returns the last measurement as is: the position extrapolated with the measured velocity
to the asked time, the measured velocity (zero when the measurement has none), and zero
acceleration. Older-than-last measurements are dropped and counted, as in the KF.
"""

from __future__ import annotations

import numpy as np

from aaal_flight.estimation.types import TargetEstimate, TargetMeasurement


class Passthrough:
    """Ideal-sensing estimator; implements ``TargetEstimator``. Always converged once fed."""

    def __init__(self) -> None:
        # the last measurement and its velocity (zero when it has none), as floats
        self._last: tuple[TargetMeasurement, np.ndarray] | None = None
        self.dropped_out_of_order = 0

    def update(self, meas: TargetMeasurement) -> None:
        if self._last is not None and meas.t_meas_s < self._last[0].t_meas_s:
            self.dropped_out_of_order += 1
            return
        v = (np.zeros(3) if meas.v_enu_m_s is None
             else np.asarray(meas.v_enu_m_s, dtype=float).copy())
        self._last = (meas, v)

    def estimate(self, t_s: float) -> TargetEstimate | None:
        if self._last is None:
            return None
        meas, v = self._last
        return TargetEstimate(
            t_s=t_s,
            p_enu_m=meas.p_enu_m + (t_s - meas.t_meas_s) * v,  # floats: v is
            v_enu_m_s=v.copy(),
            a_enu_m_s2=np.zeros(3),
        )

    @property
    def converged(self) -> bool:
        return self._last is not None
