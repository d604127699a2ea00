"""What PX4's EKF2 knows about the vehicle's position: indoors from external vision, outdoors GPS.

Pure: no sockets, no clock; every call takes the stub's time ``t_s``. :class:`Px4Vehicle` steps
it with the plant's true motion (what the IMU integrates) and feeds it the EV samples the MAVLink
edge received; its position controller and its telemetry read the *estimate*, never the truth.

PX4 behaviour kept (sources in docs/stub-vehicle.md, "Indoors"):

* **Indoors (the default)** there is no GNSS. The horizontal position is valid only once EKF2
  fuses external vision (``EKF2_EV_CTRL`` bit 0, horizontal position); ``LOCAL_POSITION_NED`` is
  sent only while it is valid (PX4's stream checks ``xy_valid``). An EV sample is placed on the
  EKF's delayed horizon at its receipt minus ``EKF2_EV_DELAY``: the estimate is the truth moved
  by the error the EV sample had against the truth *at that time*, so a pose that lags more or
  less than ``EKF2_EV_DELAY`` says is fused as a position error while moving, as on PX4. The first
  sample resets the position to the EV (EKF2 "reset to vision"), later ones correct it with a
  first-order gain.
* Height: from EV when ``EKF2_EV_CTRL`` bit 1 (vertical position) is set, else from the
  barometer (valid from boot; baro drift is not modelled).
* **EV stops**: EKF2 dead-reckons on the IMU; the estimate drifts (an accelerometer bias of
  :data:`DEAD_RECKONING_BIAS_M_S2`) and the horizontal position turns invalid once nothing has
  aided it for ``EKF2_NOAID_TOUT`` (commander's mode requirements then fail: failsafe).
* **Global position and home** exist indoors only after an origin is set
  (SET_GPS_GLOBAL_ORIGIN, refused while GPS is in use) and while the local position is valid;
  the home is set when the global position first becomes valid while disarmed, and again at
  arming (commander's HomePosition).
* **Outdoors** (``gps=True``): GPS-aided from boot, origin and home at the configured location,
  the estimate is the truth.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from sim_stub.params import ParamStore

# EKF2_EV_CTRL bits (PX4 ekf2_params: 0 horizontal position, 1 vertical position, 2 velocity,
# 3 yaw).
EV_CTRL_HPOS = 1
EV_CTRL_VPOS = 2
# A stub choice, not a PX4 number: the accelerometer bias the estimate drifts with while
# dead-reckoning (a small IMU's bias after calibration is of this order).
DEAD_RECKONING_BIAS_M_S2 = np.array([0.05, 0.03, 0.0])
# Correction gain per fused EV sample after the first (a first-order stand-in for the EKF's
# Kalman gain with a mocap's millimetre noise: the estimate follows the EV within a few samples).
EV_GAIN = 0.3
# How much true motion is kept to place a delayed EV sample (EKF2_EV_DELAY is at most 300 ms).
TRUTH_SPAN_S = 1.0


@dataclass(frozen=True)
class GeoOrigin:
    """The EKF's global origin (WGS-84 degrees, AMSL metres)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class HomePosition:
    """PX4's home: local ENU position and the global position it maps to."""

    p_enu_m: np.ndarray
    origin: GeoOrigin


class Ekf2Position:
    """The position part of EKF2 (+ commander's home) for one vehicle."""

    def __init__(self, params: ParamStore, *, gps: bool = False,
                 gps_origin: GeoOrigin | None = None) -> None:
        self.params = params
        self.gps = gps
        self.origin: GeoOrigin | None = gps_origin if gps else None
        self.home: HomePosition | None = None
        self.ev_received = 0
        self.ev_fused = 0
        self.ev_ignored = 0  # received while EKF2_EV_CTRL does not use them
        self._truth: deque[tuple[float, np.ndarray]] = deque()
        self._offset = np.zeros(3)       # estimate − truth
        self._drift_v = np.zeros(3)      # d(offset)/dt while dead-reckoning
        self._t_aided: float | None = 0.0 if gps else None  # last horizontal aiding
        self._pending: deque[tuple[float, np.ndarray]] = deque()  # (sample time, p_enu)
        self._p_true = np.zeros(3)
        self._v_true = np.zeros(3)
        self._t = 0.0

    # ----------------------------------------------------------------- inputs
    def step(self, t_s: float, p_true_enu_m: np.ndarray, v_true_enu_m_s: np.ndarray,
             armed: bool) -> None:
        """Advance to ``t_s`` with the plant's true motion (the IMU's view of it)."""
        dt = max(0.0, t_s - self._t)
        self._t = t_s
        self._p_true = np.asarray(p_true_enu_m, float).copy()
        self._v_true = np.asarray(v_true_enu_m_s, float).copy()
        self._truth.append((t_s, self._p_true))
        while self._truth and self._truth[0][0] < t_s - TRUTH_SPAN_S:
            self._truth.popleft()
        if not self.gps:
            self._fuse_due(t_s)
            if self._t_aided is not None and t_s - self._t_aided > 2 * self._ev_interval_s():
                # no EV for two sample intervals: the EKF dead-reckons (EKF2 stops EV fusion)
                self._drift_v = self._drift_v + DEAD_RECKONING_BIAS_M_S2 * dt
                self._offset = self._offset + self._drift_v * dt
        if self.home is None and not armed and self.global_valid(t_s):
            self._set_home()

    def ev_sample(self, t_s: float, p_enu_m: np.ndarray) -> None:
        """An EV position (ODOMETRY / VISION_POSITION_ESTIMATE, converted to ENU) received at
        ``t_s``: queued for the EKF's delayed horizon at ``t_s − EKF2_EV_DELAY``."""
        self.ev_received += 1
        p = np.asarray(p_enu_m, float)
        ctrl = int(self.params.get("EKF2_EV_CTRL"))
        if not ctrl & (EV_CTRL_HPOS | EV_CTRL_VPOS) or not np.all(np.isfinite(p)):
            self.ev_ignored += 1
            return
        delay_s = self.params.get("EKF2_EV_DELAY") / 1000.0
        self._pending.append((t_s - delay_s, p))
        self._fuse_due(t_s)

    def on_arm(self, t_s: float) -> None:
        """Commander updates the home at arming when the global position is valid."""
        if self.global_valid(t_s):
            self._set_home()

    def set_origin(self, t_s: float, origin: GeoOrigin) -> tuple[bool, str]:
        """SET_GPS_GLOBAL_ORIGIN. EKF2 takes it only while it does not use GPS."""
        if self.gps:
            return False, "origin refused: GPS in use"
        if not (-90 <= origin.lat_deg <= 90 and -180 <= origin.lon_deg <= 180
                and math.isfinite(origin.alt_m)):
            return False, f"origin refused: {origin} out of range"
        self.origin = origin
        return True, ""

    # ----------------------------------------------------------------- outputs
    @property
    def p_enu_m(self) -> np.ndarray:
        """The estimated position (what LOCAL_POSITION_NED and the controllers use)."""
        return self._p_true + self._offset

    @property
    def v_enu_m_s(self) -> np.ndarray:
        return self._v_true + self._drift_v

    def local_valid(self, t_s: float) -> bool:
        """PX4's ``vehicle_local_position.xy_valid``."""
        if self.gps:
            return True
        if self._t_aided is None:
            return False
        return t_s - self._t_aided <= self.params.get("EKF2_NOAID_TOUT") / 1e6

    def alt_valid(self, t_s: float) -> bool:
        """``z_valid``: the barometer (or EV height) is there from boot."""
        return True

    def global_valid(self, t_s: float) -> bool:
        """``vehicle_global_position`` valid: an origin and a valid local position."""
        return self.origin is not None and self.local_valid(t_s)

    def aided(self, t_s: float) -> bool:
        """Horizontal aiding active now (GPS, or EV fused within two sample intervals)."""
        return self.gps or (self._t_aided is not None
                            and t_s - self._t_aided <= 2 * self._ev_interval_s())

    # ----------------------------------------------------------------- internals
    @staticmethod
    def _ev_interval_s() -> float:
        # EKF2 stops EV fusion after 2 × its max EV interval (200 ms) without data
        return 0.2

    def _truth_at(self, t_s: float) -> np.ndarray | None:
        if not self._truth or t_s < self._truth[0][0] - 1e-9:
            return None
        prev = self._truth[0]
        for t, p in self._truth:
            if t >= t_s:
                if t == prev[0]:
                    return p
                w = (t_s - prev[0]) / (t - prev[0])
                return prev[1] + w * (p - prev[1])
            prev = (t, p)
        return self._truth[-1][1]

    def _fuse_due(self, t_s: float) -> None:
        ctrl = int(self.params.get("EKF2_EV_CTRL"))
        while self._pending and self._pending[0][0] <= t_s:
            t_sample, p_ev = self._pending.popleft()
            truth = self._truth_at(t_sample)
            if truth is None:  # older than the EKF's buffer: dropped, as EKF2 drops it
                continue
            err = p_ev - truth  # what the EV says the offset is, at its own time
            mask = np.array([bool(ctrl & EV_CTRL_HPOS)] * 2 + [bool(ctrl & EV_CTRL_VPOS)])
            first = not self.aided(t_s) and bool(ctrl & EV_CTRL_HPOS)
            gain = 1.0 if first else EV_GAIN
            self._offset = np.where(mask, self._offset + gain * (err - self._offset),
                                    self._offset)
            if ctrl & EV_CTRL_HPOS:
                self._t_aided = t_s
                self._drift_v = np.zeros(3)
            self.ev_fused += 1

    def _set_home(self) -> None:
        assert self.origin is not None
        self.home = HomePosition(self.p_enu_m.copy(), self.origin)
