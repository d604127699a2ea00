"""What the app learns of the follower's own state: PX4's EKF2 output after the MAVLink link.

The app never sees the plant's true state. EKF2 fuses the IMU with external vision or GPS and
publishes an estimate that trails the truth (its fusion horizon, vision delay ``EKF2_EV_DELAY``
misfit) and is noisy; MAVLink then carries it to the app a few milliseconds later. Both are
modelled together: the estimate at time t is the true state at ``t − ekf_lag_s −
telemetry_delay_s`` plus white noise on position and velocity (world ENU). The attitude is
delayed, not perturbed (EKF2's attitude is good to a fraction of a degree).

Setpoints travel the other way with ``setpoint_delay_s`` (applied by the plant,
:class:`sim_stub.quadrotor.Quadrotor`). Deterministic for a given ``numpy.random.Generator``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mocap.base.tomlconf import bounds


@dataclass(frozen=True)
class LinkParams:
    """Estimator lag and noise and the MAVLink delays between PX4 and the app."""

    setpoint_delay_s: float = field(default=0.01, metadata=bounds(0.0, 0.5))
    telemetry_delay_s: float = field(default=0.0, metadata=bounds(0.0, 0.5))
    ekf_lag_s: float = field(default=0.01, metadata=bounds(0.0, 0.5))
    ekf_noise_p_m: float = field(default=0.002, metadata=bounds(0.0, 1.0))
    ekf_noise_v_m_s: float = field(default=0.01, metadata=bounds(0.0, 1.0))

    @property
    def estimate_lag_s(self) -> float:
        return self.ekf_lag_s + self.telemetry_delay_s


class StateEstimate:
    """A delay line of true states with noise on read: :meth:`push` every physics step,
    :meth:`read` when the controller asks."""

    def __init__(self, link: LinkParams, rng: np.random.Generator) -> None:
        self.lag_s = link.estimate_lag_s
        self.noise_p = link.ekf_noise_p_m
        self.noise_v = link.ekf_noise_v_m_s
        self.rng = rng
        self._buf: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = deque()

    def push(self, t_s: float, p_enu_m: np.ndarray, v_enu_m_s: np.ndarray,
             q_wxyz: np.ndarray) -> None:
        self._buf.append((t_s, p_enu_m, v_enu_m_s, q_wxyz))
        # keep one sample at or before the horizon, drop the older ones
        horizon = t_s - self.lag_s
        while len(self._buf) > 1 and self._buf[1][0] <= horizon + 1e-12:
            self._buf.popleft()

    def read(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity (world ENU) and attitude (body FLU → world ENU) as estimated
        at ``t_s``: the newest pushed state not younger than the lag, plus noise."""
        if not self._buf:
            raise RuntimeError("StateEstimate.read before any push")
        horizon = t_s - self.lag_s
        _, p, v, q = self._buf[0]
        for t_k, p_k, v_k, q_k in self._buf:
            if t_k > horizon + 1e-12:
                break
            p, v, q = p_k, v_k, q_k
        p = p.copy()
        v = v.copy()
        if self.noise_p > 0.0:
            p += self.rng.normal(0.0, self.noise_p, 3)
        if self.noise_v > 0.0:
            v += self.rng.normal(0.0, self.noise_v, 3)
        return p, v, q.copy()
