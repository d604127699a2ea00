"""Constant-velocity Kalman filter of the carrier position, seed eqs. (21)–(22).

Per axis the state is ``x = [p, v]`` (world ENU) with the transition of eq. (22),
``A_KF = [[1, T], [0, 1]]``, where ``T`` is the time between the *taking* of two successive
measurements (variable). The process noise is the discretised white-acceleration model of
spectral density ``q`` (m²/s³)::

    Q(T) = q [[T³/3, T²/2], [T²/2, T]]

and the measurement is ``y = p + w``, ``w ~ N(0, r)`` with ``r = meas_noise_m²``.

Every axis sees the same measurement times and the same noise, so the covariance (and the
gain) is one 2×2 recursion shared by the three axes; only the state differs. It is kept in
plain floats: at this size that is several times faster than numpy.

Measurements that were taken *before* the last one used (out of order) are dropped and
counted in :attr:`KalmanFilter.dropped_out_of_order`; a measurement taken at the same time as
the last one is fused without propagation (``T = 0``), so duplicates cannot produce NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aaal_flight.estimation.types import TargetEstimate, TargetMeasurement
from mocap.base.tomlconf import bounds


@dataclass(frozen=True)
class KFConfig:
    """Constant-velocity KF parameters. Defaults: camera use (30 Hz, ~5 mm, 50 ms latency).

    For mocap (120–240 Hz, ~1 mm) use ``meas_noise_m = 0.001`` and
    ``accel_noise_psd_m2_s3 = 20`` (see docs/estimation.md for the measured trade-off).
    """

    meas_noise_m: float = field(default=0.005, metadata=bounds(1e-5, 1.0))
    # White-acceleration spectral density q: larger = less lag on manoeuvres, noisier v.
    accel_noise_psd_m2_s3: float = field(default=5.0, metadata=bounds(1e-4, 1e4))
    init_vel_std_m_s: float = field(default=2.0, metadata=bounds(1e-3, 100.0))
    # `converged` once the velocity 1-σ is below this (steady state: 0.31 m/s at 30 Hz) ...
    converged_vel_std_m_s: float = field(default=0.5, metadata=bounds(1e-4, 10.0))
    # ... and at least this many measurements were fused.
    converged_min_updates: int = field(default=5, metadata=bounds(1, 10_000))


class KalmanFilter:
    """Per-axis constant-velocity KF (eqs. 21–22); implements ``TargetEstimator``."""

    def __init__(self, cfg: KFConfig) -> None:
        self.cfg = cfg
        self._r = cfg.meas_noise_m**2
        self._q = cfg.accel_noise_psd_m2_s3
        self._t: float | None = None
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        # Shared covariance [[ppp, ppv], [ppv, pvv]].
        self._ppp = 0.0
        self._ppv = 0.0
        self._pvv = 0.0
        self.n_updates = 0
        self.dropped_out_of_order = 0

    def update(self, meas: TargetMeasurement) -> None:
        """Fuse one position measurement taken at ``meas.t_meas_s`` (eq. 21 + correction)."""
        y = meas.p_enu_m
        t = float(meas.t_meas_s)
        if self._t is None:
            self._t = t
            self._p = [float(y[0]), float(y[1]), float(y[2])]
            self._v = [0.0, 0.0, 0.0]
            self._ppp = self._r
            self._ppv = 0.0
            self._pvv = self.cfg.init_vel_std_m_s**2
            self.n_updates = 1
            return
        dt = t - self._t
        if dt < 0.0:
            self.dropped_out_of_order += 1
            return
        ppp, ppv, pvv = self._predicted_covariance(dt)
        s = ppp + self._r
        kp = ppp / s
        kv = ppv / s
        # Correct: P = (I − K C) P.
        self._ppp = (1.0 - kp) * ppp
        self._ppv = (1.0 - kp) * ppv
        self._pvv = pvv - kv * ppv
        p, v = self._p, self._v
        for i in range(3):
            pf = p[i] + dt * v[i]
            innov = float(y[i]) - pf
            p[i] = pf + kp * innov
            v[i] = v[i] + kv * innov
        self._t = t
        self.n_updates += 1

    def estimate(self, t_s: float) -> TargetEstimate | None:
        """State propagated to ``t_s`` with eq. (22), the filter unchanged; ``a`` is zero."""
        if self._t is None:
            return None
        tau = t_s - self._t
        p, v = self._p, self._v
        return TargetEstimate(
            t_s=t_s,
            p_enu_m=np.array([p[0] + tau * v[0], p[1] + tau * v[1], p[2] + tau * v[2]]),
            v_enu_m_s=np.array(v),
            a_enu_m_s2=np.zeros(3),
        )

    def _predicted_covariance(self, dt: float) -> tuple[float, float, float]:
        """Predict: ``P = A P Aᵀ + Q(dt)`` (eq. 22 and the white-acceleration Q)."""
        q = self._q
        return (self._ppp + dt * (2.0 * self._ppv + dt * self._pvv) + q * dt**3 / 3.0,
                self._ppv + dt * self._pvv + q * dt * dt / 2.0,
                self._pvv + q * dt)

    def covariance(self, t_s: float) -> np.ndarray | None:
        """The filter's own 2×2 covariance of ``[p, v]`` (every axis) propagated to ``t_s``,
        as :meth:`estimate` propagates the state; its ``[0, 0] + meas_noise_m²`` is the
        innovation variance of a measurement taken at ``t_s``. For consistency checks."""
        if self._t is None:
            return None
        ppp, ppv, pvv = self._predicted_covariance(t_s - self._t)
        return np.array([[ppp, ppv], [ppv, pvv]])

    @property
    def converged(self) -> bool:
        return (self.n_updates >= self.cfg.converged_min_updates
                and math.sqrt(max(self._pvv, 0.0)) <= self.cfg.converged_vel_std_m_s)

    @property
    def vel_std_m_s(self) -> float:
        """Current 1-σ velocity uncertainty (same for every axis)."""
        return math.sqrt(max(self._pvv, 0.0))
