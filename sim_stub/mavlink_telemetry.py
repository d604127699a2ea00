"""What the stub vehicle streams: PX4's telemetry messages, encoded from its simulated state.

:class:`Px4Telemetry` is mixed into :class:`sim_stub.mavlink_vehicle.MavlinkVehicle`; it reads
the vehicle's ``sim`` (:class:`sim_stub.px4_vehicle.Px4Vehicle`), ``mav`` (the pymavlink
encoder), ``cfg``, ``params`` and ``sensor_faults``, and sends through its ``send``. Each stream
is one ``_msg_<name>`` method, looked up by name, so a test can replace one message on one
vehicle. Conversions ENU/FLU → NED/FRD go through :mod:`mocap.base.frames` only.

Position messages carry EKF2's estimate (``sim.nav``), and only while PX4 would send them:
LOCAL_POSITION_NED while the local position is valid (PX4's stream checks ``xy_valid``),
GLOBAL_POSITION_INT while the global position is, HOME_POSITION once a home is set
(``valid_hpos``). An encoder returns ``None`` for a message PX4 would not send now.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mocap.base.frames import enu_to_ned, flu_to_frd, quat_enu_flu_to_ned_frd, yaw_enu_to_ned
from sim_stub.px4_modes import base_mode, encode_custom_mode

if TYPE_CHECKING:
    from sim_stub.params import ParamStore
    from sim_stub.px4_vehicle import Px4Vehicle
    from sim_stub.vehicle_config import StubVehicleConfig

M = mavlink
EARTH_RADIUS_M = 6_378_137.0
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0 official

# Telemetry streams (message name → default rate in Hz), like PX4's onboard MAVLink mode.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 1.0,
    "BATTERY_STATUS": 1.0,
    "HOME_POSITION": 0.5,
    "ATTITUDE_QUATERNION": 50.0,
    "ATTITUDE": 50.0,  # MAVSDK's attitude_euler comes from this one
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 30.0,
}
# Messages the vehicle can send on request (the streams and AUTOPILOT_VERSION), by id.
MSG_IDS = {name: getattr(M, f"MAVLINK_MSG_ID_{name}") for name in
           (*DEFAULT_RATES_HZ, "AUTOPILOT_VERSION", "GPS_GLOBAL_ORIGIN")}
MSG_NAMES = {v: k for k, v in MSG_IDS.items()}

# Present on every vehicle (PX4's SYS_STATUS stream maps its health components onto these; GPS
# is added only when the vehicle has one, and PX4 never sets VISION_POSITION: SYS_STATUS.hpp).
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
            | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)
# Sensor names accepted by :meth:`MavlinkVehicle.set_sensor_fault` (for fault tests).
SENSOR_BITS = {
    "gyro": M.MAV_SYS_STATUS_SENSOR_3D_GYRO, "accel": M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    "mag": M.MAV_SYS_STATUS_SENSOR_3D_MAG, "gps": M.MAV_SYS_STATUS_SENSOR_GPS,
    "vision": M.MAV_SYS_STATUS_SENSOR_VISION_POSITION, "prearm": M.MAV_SYS_STATUS_PREARM_CHECK,
    "battery": M.MAV_SYS_STATUS_SENSOR_BATTERY,
}


class Px4Telemetry:
    """The streams of one vehicle at their rates (``rates_hz``), and their encoders."""

    cfg: StubVehicleConfig
    sim: Px4Vehicle
    params: ParamStore
    mav: M.MAVLink
    sensor_faults: int
    rates_hz: dict[str, float]
    _next_due: dict[str, float]
    _last_hb_state: tuple | None
    sent: Counter[str]
    # and, from the vehicle: ``t_s`` (seconds since boot) and ``send(msg)``

    def _heartbeat_if_changed(self) -> None:
        state = (self.sim.mode, self.sim.armed)
        if state != self._last_hb_state:
            self._send_named("HEARTBEAT")

    def send_due(self, t: float) -> None:
        """Send every stream whose time has come, and a heartbeat at once on a mode change."""
        self.send_statustexts()
        self._heartbeat_if_changed()
        for name, hz in self.rates_hz.items():
            if hz <= 0 or t < self._next_due[name]:
                continue
            self._send_named(name)
            # keep the phase (no drift) unless far behind
            nxt = self._next_due[name] + 1.0 / hz
            self._next_due[name] = nxt if nxt > t else t + 1.0 / hz

    def _send_named(self, name: str) -> bool:
        """Send ``name`` now; False when PX4 would not send it in this state."""
        msg = getattr(self, "_msg_" + name.lower())()
        if msg is None:
            return False
        self.send(msg)
        return True

    def send_statustexts(self) -> None:
        """The STATUSTEXTs the simulated PX4 queued (pre-arm failures, failsafes)."""
        while self.sim.statustexts:
            severity, text = self.sim.statustexts.pop(0)
            self.send(self.mav.statustext_encode(severity, text.encode()[:50]))

    def _boot_ms(self) -> int:
        """time_boot_ms of a state message: the time of the physics step whose state it
        carries, as PX4 stamps its estimator's sample (not the send, which comes later)."""
        return int(self.sim.t_s * 1000) & 0xFFFFFFFF

    def _msg_heartbeat(self) -> M.MAVLink_message:
        s = self.sim
        self._last_hb_state = (s.mode, s.armed)
        state = (M.MAV_STATE_CRITICAL if s.crashed else
                 M.MAV_STATE_ACTIVE if s.armed else M.MAV_STATE_STANDBY)
        return self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                         base_mode(s.mode, s.armed), encode_custom_mode(s.mode),
                                         state)

    def _msg_sys_status(self) -> M.MAVLink_message:
        """As PX4's SYS_STATUS stream: a component's health bit is set unless it reports an
        error, so an absent GPS is "healthy" but not present (MAVSDK then says no global
        position); XY_POSITION_CONTROL is the local-position estimate's health; PREARM_CHECK
        is set when arming is possible in the current mode."""
        s, t = self.sim, self.sim.t_s
        present = _SENSORS | (M.MAV_SYS_STATUS_SENSOR_GPS if s.gps else 0)
        health = (present | M.MAV_SYS_STATUS_SENSOR_GPS) & ~self.sensor_faults
        if not s.nav.local_valid(t):
            health &= ~M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        if s.armed or s._arming_check(t) is not None:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        enabled = present | (~health & 0xFFFFFFFF & M.MAV_SYS_STATUS_SENSOR_GPS)
        b = s.battery
        return self.mav.sys_status_encode(
            present, enabled, health, 200, int(b.voltage_v * 1000),
            int(b.current_a * 100), int(b.remaining * 100), 0, 0, 0, 0, 0, 0)

    def _msg_extended_sys_state(self) -> M.MAVLink_message:
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED,
                                                  int(self.sim.landed_state))

    def _msg_battery_status(self) -> M.MAVLink_message:
        b = self.sim.battery
        cell_mv = int(b.voltage_v / b.cells * 1000)
        volts = [cell_mv] * b.cells + [65535] * (10 - b.cells)
        return self.mav.battery_status_encode(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500, volts,
            int(b.current_a * 100), int(b.used_mah), -1, int(b.remaining * 100))

    def _geodetic(self, p_enu: np.ndarray) -> tuple[int, int, int]:
        """The global position of local ``p_enu`` about EKF2's origin (caller checks it)."""
        o = self.sim.nav.origin
        assert o is not None
        lat0 = math.radians(o.lat_deg)
        lat = o.lat_deg + math.degrees(p_enu[1] / EARTH_RADIUS_M)
        lon = o.lon_deg + math.degrees(p_enu[0] / (EARTH_RADIUS_M * math.cos(lat0)))
        return int(lat * 1e7), int(lon * 1e7), int((o.alt_m + p_enu[2]) * 1000)

    def _msg_gps_global_origin(self) -> M.MAVLink_message | None:
        o = self.sim.nav.origin
        if o is None:
            return None
        return self.mav.gps_global_origin_encode(int(o.lat_deg * 1e7), int(o.lon_deg * 1e7),
                                                 int(o.alt_m * 1000), int(self.t_s * 1e6))

    def _msg_home_position(self) -> M.MAVLink_message | None:
        h = self.sim.home_enu_m
        if h is None:
            return None
        lat, lon, alt = self._geodetic(h)
        x, y, z = enu_to_ned(h)
        return self.mav.home_position_encode(lat, lon, alt, x, y, z, [1.0, 0.0, 0.0, 0.0],
                                             0.0, 0.0, 0.0, int(self.t_s * 1e6))

    def _msg_autopilot_version(self) -> M.MAVLink_message:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        return self.mav.autopilot_version_encode(
            caps, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            0x5354554200000000 + self.cfg.system_id)  # "STUB" + system id

    def _msg_attitude_quaternion(self) -> M.MAVLink_message:
        st = self.sim.state
        q = quat_enu_flu_to_ned_frd(st.q_wxyz)
        r = flu_to_frd(st.omega_flu_rad_s)
        return self.mav.attitude_quaternion_encode(self._boot_ms(), *q, *r)

    def _msg_attitude(self) -> M.MAVLink_message:
        st = self.sim.state
        w, x, y, z = quat_enu_flu_to_ned_frd(st.q_wxyz)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        r = flu_to_frd(st.omega_flu_rad_s)
        return self.mav.attitude_encode(self._boot_ms(), roll, pitch, yaw, *r)

    def _msg_local_position_ned(self) -> M.MAVLink_message | None:
        nav = self.sim.nav
        if not nav.local_valid(self.sim.t_s):
            return None
        return self.mav.local_position_ned_encode(self._boot_ms(), *enu_to_ned(nav.p_enu_m),
                                                  *enu_to_ned(nav.v_enu_m_s))

    def _msg_global_position_int(self) -> M.MAVLink_message | None:
        nav = self.sim.nav
        if not nav.global_valid(self.sim.t_s):
            return None
        lat, lon, alt = self._geodetic(nav.p_enu_m)
        home = self.sim.home_enu_m
        rel = int((nav.p_enu_m[2] - (home[2] if home is not None else 0.0)) * 1000)
        vn, ve, vd = (int(round(c * 100)) for c in enu_to_ned(nav.v_enu_m_s))
        hdg = int(round(math.degrees(yaw_enu_to_ned(self.sim.yaw_enu_rad)) * 100)) % 36000
        return self.mav.global_position_int_encode(self._boot_ms(), lat, lon, alt, rel,
                                                   vn, ve, vd, hdg)
