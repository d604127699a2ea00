"""The stub vehicle on the wire: MAVLink 2 over UDP, answering like PX4 SITL, flown by MAVSDK.

Each vehicle is a :class:`MavlinkVehicle` (an asyncio datagram endpoint bound on loopback) that
sends to the port its ground side listens on, as PX4 SITL does: MAVSDK connects with
``udpin://0.0.0.0:<gcs_port>`` and answers to the stub's source address. A :class:`StubWorld`
steps all vehicles together in real time (so the follower can rest on the carrier's moving pad)
and sends each vehicle's telemetry at its rates.

Conversions NED/FRD ↔ ENU/FLU go through :mod:`mocap.base.frames` only; inside, everything is the
project's ENU/FLU SI. Times recorded for tests (:class:`Recorder`) are ``time.monotonic()`` at
receipt, the same clock the app and MAVSDK callers read, so latencies can be measured.

For tests: :func:`running_stub` starts a world on free ports and stops it::

    async with running_stub() as world:
        url = world.vehicles[0].mavsdk_url      # "udpin://0.0.0.0:<port>"
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import socket
import time
from collections import Counter, deque
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mocap.base.frames import (
    enu_to_ned,
    flu_to_frd,
    ned_to_enu,
    quat_enu_flu_to_ned_frd,
    quat_ned_frd_to_enu_flu,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from mocap.base.tomlconf import bounds, positive
from sim_stub.params import ParamError, ParamStore, decode_value, encode_value
from sim_stub.position_controller import PositionSetpoint
from sim_stub.px4_modes import (
    FlightMode,
    base_mode,
    encode_custom_mode,
    mode_from_main_sub,
)
from sim_stub.px4_vehicle import AttitudeTarget, CmdResult, Px4Vehicle, VehicleRules
from sim_stub.quadrotor import Ground, QuadrotorParams
from sim_stub.world_streams import TruePose, pad_pose

M = mavlink
EARTH_RADIUS_M = 6_378_137.0
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM p2: force (PX4 kill when disarming)
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0 official

# ATTITUDE_TARGET_TYPEMASK bits (named here: not all pymavlink versions define them all).
_THRUST_BODY_SET = 32
_THROTTLE_IGNORE = 64
_ATT_IGNORE = 128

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
_MSG_IDS = {name: getattr(M, f"MAVLINK_MSG_ID_{name}") for name in
            (*DEFAULT_RATES_HZ, "AUTOPILOT_VERSION")}
_MSG_NAMES = {v: k for k, v in _MSG_IDS.items()}

_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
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


@dataclass(frozen=True)
class StubVehicleConfig:
    """One stub vehicle. Ports: ``gcs_port`` is where the ground side (MAVSDK) listens.

    A TOML ``[[vehicles]]`` table of :class:`sim_stub.stub_config.StubConfig`.
    """

    name: str = "follower"
    system_id: int = field(default=1, metadata=bounds(1, 250))
    gcs_host: str = "127.0.0.1"
    gcs_port: int = field(default=14540, metadata=bounds(1, 65535))
    bind_host: str = "127.0.0.1"
    bind_port: int = field(default=0, metadata=bounds(0, 65535))  # the stub's own; 0: any
    p0_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw0_rad: float = field(default=0.0, metadata=bounds(-math.pi, math.pi))
    home_lat_deg: float = field(default=47.397742, metadata=bounds(-90, 90))  # PX4 SITL's
    home_lon_deg: float = field(default=8.545594, metadata=bounds(-180, 180))
    home_alt_m: float = 488.0
    rates_hz: tuple[tuple[str, float], ...] = ()  # overrides of DEFAULT_RATES_HZ
    param_overrides: tuple[tuple[str, float], ...] = ()
    quad: QuadrotorParams = field(default_factory=QuadrotorParams)
    rules: VehicleRules = field(default_factory=VehicleRules)
    # Carrier pad geometry (used when this vehicle is the carrier): pad top above the
    # vehicle's origin, the pad's radius, and the radius of the carrier's whole top.
    pad_height_m: float = field(default=0.1, metadata=bounds(0.0, 2.0))
    pad_radius_m: float = field(default=0.3, metadata=positive())
    top_radius_m: float = field(default=0.6, metadata=positive())

    def __post_init__(self) -> None:
        unknown = [n for n, _ in self.rates_hz if n not in DEFAULT_RATES_HZ]
        if unknown:
            raise ValueError(f"rates_hz: unknown stream {unknown[0]!r}, expected one of "
                             + ", ".join(DEFAULT_RATES_HZ))
        bad = [n for n, _ in self.param_overrides if n not in ParamStore()]
        if bad:
            raise ValueError(f"param_overrides: unknown parameter {bad[0]!r}")


@dataclass(frozen=True)
class Received:
    """One message the stub took in: receive time (``time.monotonic()``), type and fields."""

    t_mono_s: float
    kind: str
    fields: dict


class Recorder:
    """What a vehicle received, for tests: setpoints, external-vision poses, commands."""

    def __init__(self, maxlen: int = 200_000) -> None:
        self.attitude_targets: deque[Received] = deque(maxlen=maxlen)
        self.position_targets: deque[Received] = deque(maxlen=maxlen)
        self.vision: deque[Received] = deque(maxlen=maxlen)  # ODOMETRY, VISION_POSITION_*
        self.commands: deque[Received] = deque(maxlen=maxlen)  # with the result sent
        self.counts: Counter[str] = Counter()  # messages by type, "BAD_DATA", "UNKNOWN"
        self.bad_bytes = 0
        self.last_error = ""  # the last exception a handler caught (a stub bug, if any)


class _Tx:
    """File-like sink pymavlink writes packed messages to."""

    def __init__(self, vehicle: MavlinkVehicle) -> None:
        self._v = vehicle

    def write(self, buf: bytes) -> None:
        self._v._sendto(buf)


class MavlinkVehicle(asyncio.DatagramProtocol):
    """One PX4-like vehicle on UDP. Use through :class:`StubWorld`."""

    def __init__(self, cfg: StubVehicleConfig, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.cfg = cfg
        self._clock = clock
        self._t0 = clock()
        self.params = ParamStore(overrides={"MAV_SYS_ID": cfg.system_id,
                                            **dict(cfg.param_overrides)})
        self.sim = Px4Vehicle(quad_params=cfg.quad, params=self.params, rules=cfg.rules,
                              p0_enu_m=cfg.p0_enu_m, yaw0_rad=cfg.yaw0_rad)
        self.recorder = Recorder()
        self.mav = M.MAVLink(_Tx(self), srcSystem=cfg.system_id,
                             srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.transport: asyncio.DatagramTransport | None = None
        self.rates_hz = {**DEFAULT_RATES_HZ, **dict(cfg.rates_hz)}
        self._next_due = dict.fromkeys(self.rates_hz, 0.0)
        self.sensor_faults = 0  # SYS_STATUS health bits cleared (fault injection)
        self.sent: Counter[str] = Counter()
        self._last_hb_state: tuple | None = None
        self.gcs_addr = (cfg.gcs_host, cfg.gcs_port)

    # ----------------------------------------------------------------- plumbing
    @property
    def t_s(self) -> float:
        """Seconds since this vehicle booted (time_boot_ms / 1000)."""
        return self._clock() - self._t0

    @property
    def port(self) -> int:
        """The stub's own UDP port (where to send garbage, or MAVProxy's ``--master``)."""
        assert self.transport is not None
        return self.transport.get_extra_info("sockname")[1]

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://0.0.0.0:{self.cfg.gcs_port}"

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def _sendto(self, buf: bytes) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(buf, self.gcs_addr)

    def send(self, msg: M.MAVLink_message) -> None:
        self.mav.send(msg)
        self.sent[msg.get_type()] += 1

    def set_sensor_fault(self, sensor: str, faulty: bool = True) -> None:
        """Clear (or restore) a SYS_STATUS health bit: ``gyro``, ``gps``, ``prearm``, …"""
        bit = SENSOR_BITS[sensor]
        self.sensor_faults = self.sensor_faults | bit if faulty else self.sensor_faults & ~bit

    # ----------------------------------------------------------------- receive
    def datagram_received(self, data: bytes, addr: tuple) -> None:
        t_mono = self._clock()
        # MAVLink packets never span UDP datagrams: start each datagram with an empty parser
        # buffer, so a truncated packet cannot swallow the start of the next datagram.
        mav = self.mav
        if mav.buf_len() > 0:
            self.recorder.counts["TRUNCATED"] += 1
            self.recorder.bad_bytes += mav.buf_len()
        mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - garbage must never stop the vehicle
            self.recorder.counts["BAD_DATA"] += 1
            self.recorder.bad_bytes += len(data)
            return
        for msg in msgs:
            try:
                self._handle(msg, t_mono)
            except Exception as e:  # noqa: BLE001 - a malformed field must not stop it either
                self.recorder.counts["HANDLER_ERROR"] += 1
                self.recorder.last_error = f"{msg.get_type()}: {e!r}"

    def _handle(self, msg: M.MAVLink_message, t_mono: float) -> None:
        kind = msg.get_type()
        rec = self.recorder
        if kind == "BAD_DATA":
            rec.counts["BAD_DATA"] += 1
            rec.bad_bytes += len(msg.get_msgbuf())
            return
        rec.counts[kind] += 1
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.cfg.system_id):
            rec.counts["NOT_FOR_ME"] += 1
            return
        t = self.t_s
        handler = _HANDLERS.get(kind)
        if handler is None:
            rec.counts["UNKNOWN"] += 1
            return
        handler(self, msg, t, t_mono)

    def _on_command(self, msg, t: float, t_mono: float) -> None:
        if msg.target_component not in (0, M.MAV_COMP_ID_AUTOPILOT1):
            # for a camera, gimbal, ... component this vehicle does not have: PX4's autopilot
            # stays silent too (an ack from component 1 would answer for someone else)
            self.recorder.counts["NOT_FOR_ME"] += 1
            return
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            p += [msg.x, msg.y, msg.z]
        else:
            p += [msg.param5, msg.param6, msg.param7]
        # MAVSDK sends unused params as NaN: read them as 0 (PX4 does the same)
        p = [0.0 if not math.isfinite(x) else float(x) for x in p]
        result, why = self._command(int(msg.command), p, t)
        self.send(self.mav.command_ack_encode(
            msg.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        self.recorder.commands.append(Received(t_mono, msg.get_type(), {
            "command": int(msg.command), "params": p, "result": result.name, "why": why}))
        self._heartbeat_if_changed()

    def _command(self, cmd: int, p: list[float], t: float) -> tuple[CmdResult, str]:
        s = self.sim
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(round(p[1])) == FORCE_MAGIC
            if p[0] > 0.5:
                if self.sensor_faults and not force and not s.armed:
                    # PX4's pre-arm checks: an unhealthy sensor (as SYS_STATUS shows) denies
                    return s._deny(t, f"arm: pre-arm checks failed (health bits "
                                      f"0x{self.sensor_faults:x} cleared)")
                return s.arm(t, force)
            return s.disarm(t, force, "command")
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return s.takeoff(t)
        if cmd == M.MAV_CMD_NAV_LAND:
            return s.land(t)
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return s.set_mode(t, FlightMode.RTL)
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return s.set_mode(t, FlightMode.HOLD)
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5:
                return s.disarm(t, force=True, reason="flight termination")
            return CmdResult.ACCEPTED, ""
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return CmdResult.UNSUPPORTED, "only custom modes"
            mode = mode_from_main_sub(int(p[1]), int(p[2]))
            if mode is None:
                return CmdResult.UNSUPPORTED, f"mode main={p[1]} sub={p[2]}"
            return s.set_mode(t, mode)
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _MSG_NAMES.get(int(p[0]))
            if name is None or name == "AUTOPILOT_VERSION":
                return CmdResult.DENIED, f"no stream for message {int(p[0])}"
            us = p[1]
            self.rates_hz[name] = (DEFAULT_RATES_HZ[name] if us == 0
                                   else 0.0 if us < 0 else 1e6 / us)
            self._next_due[name] = 0.0
            return CmdResult.ACCEPTED, ""
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            name = _MSG_NAMES.get(int(p[0]))
            if name is None:
                return CmdResult.DENIED, f"cannot send message {int(p[0])}"
            self._send_named(name)
            return CmdResult.ACCEPTED, ""
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_named("AUTOPILOT_VERSION")
            return CmdResult.ACCEPTED, ""
        self.recorder.counts["UNSUPPORTED_COMMAND"] += 1
        return CmdResult.UNSUPPORTED, f"command {cmd}"

    def _on_set_mode(self, msg, t: float, t_mono: float) -> None:
        mode = mode_from_main_sub((msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF)
        if mode is not None:
            self.sim.set_mode(t, mode)
        self._heartbeat_if_changed()

    def _on_attitude_target(self, msg, t: float, t_mono: float) -> None:
        mask = msg.type_mask
        q = None
        if not mask & _ATT_IGNORE:
            q = quat_ned_frd_to_enu_flu(np.array(msg.q, dtype=float))
        prev = self.sim._att_sp.thrust_norm if self.sim._att_sp is not None else 0.0
        if mask & _THROTTLE_IGNORE:
            thrust = prev
        elif mask & _THRUST_BODY_SET:
            thrust = -float(msg.thrust_body[2])  # body FRD z points down
        else:
            thrust = float(msg.thrust)
        if not math.isfinite(thrust) or (q is not None and not np.all(np.isfinite(q))):
            self.recorder.counts["REJECTED_SETPOINT"] += 1
            return
        target = AttitudeTarget(q, thrust)
        self.sim.set_attitude_target(t, target)
        self.recorder.attitude_targets.append(Received(t_mono, "SET_ATTITUDE_TARGET", {
            "t_s": t, "q_enu_flu_wxyz": q, "thrust_norm": thrust, "type_mask": mask,
            "q_ned_frd_wxyz": tuple(msg.q)}))

    def _on_position_target(self, msg, t: float, t_mono: float) -> None:
        mask = msg.type_mask
        if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            self.recorder.counts["UNSUPPORTED_FRAME"] += 1
            return

        def vec(vals, bits) -> np.ndarray:
            v = np.array([np.nan if mask & b else float(x) for x, b in zip(vals, bits,
                                                                            strict=True)])
            return ned_to_enu(v)

        p = vec((msg.x, msg.y, msg.z), (1, 2, 4))
        v = vec((msg.vx, msg.vy, msg.vz), (8, 16, 32))
        a = vec((msg.afx, msg.afy, msg.afz), (64, 128, 256))
        yaw = math.nan if mask & 1024 else yaw_ned_to_enu(float(msg.yaw))
        sp = PositionSetpoint(p_enu_m=p, v_enu_m_s=v, a_enu_m_s2=a, yaw_enu_rad=yaw)
        self.sim.set_position_target(t, sp)
        self.recorder.position_targets.append(Received(t_mono, "SET_POSITION_TARGET_LOCAL_NED", {
            "t_s": t, "p_enu_m": p, "v_enu_m_s": v, "a_enu_m_s2": a, "yaw_enu_rad": yaw,
            "type_mask": mask}))

    def _on_vision(self, msg, t: float, t_mono: float) -> None:
        self.recorder.vision.append(Received(t_mono, msg.get_type(), msg.to_dict()))

    def _on_param_read(self, msg, t: float, t_mono: float) -> None:
        try:
            name = (msg.param_id if msg.param_index < 0
                    else self.params.name_at(int(msg.param_index)))
            self._send_param(name)
        except ParamError:
            self.recorder.counts["UNKNOWN_PARAM"] += 1  # PX4 stays silent; the client times out

    def _on_param_list(self, msg, t: float, t_mono: float) -> None:
        for i in range(len(self.params)):
            self._send_param(self.params.name_at(i))

    def _on_param_set(self, msg, t: float, t_mono: float) -> None:
        name = msg.param_id
        try:
            spec = self.params.spec(name)
        except ParamError:
            self.recorder.counts["UNKNOWN_PARAM"] += 1
            return
        with contextlib.suppress(ValueError):  # out of bounds: PX4 answers the old value
            self.params.set(name, decode_value(spec, msg.param_value))
        self._send_param(name)

    def _send_param(self, name: str) -> None:
        spec = self.params.spec(name)
        self.send(self.mav.param_value_encode(
            name.encode(), encode_value(spec, self.params.get(name)), spec.type,
            len(self.params), self.params.index(name)))

    def _on_timesync(self, msg, t: float, t_mono: float) -> None:
        if msg.tc1 == 0:
            self.send(self.mav.timesync_encode(int(self._clock() * 1e9), msg.ts1))

    def _on_ping(self, msg, t: float, t_mono: float) -> None:
        if msg.target_system == 0:  # a request (a reply names its target)
            self.send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                           msg.get_srcComponent()))

    # ----------------------------------------------------------------- send
    def _heartbeat_if_changed(self) -> None:
        state = (self.sim.mode, self.sim.armed)
        if state != self._last_hb_state:
            self._send_named("HEARTBEAT")

    def send_due(self, t: float) -> None:
        """Send every stream whose time has come, and a heartbeat at once on a mode change."""
        self._heartbeat_if_changed()
        for name, hz in self.rates_hz.items():
            if hz <= 0 or t < self._next_due[name]:
                continue
            self._send_named(name)
            # keep the phase (no drift) unless far behind
            nxt = self._next_due[name] + 1.0 / hz
            self._next_due[name] = nxt if nxt > t else t + 1.0 / hz

    def _send_named(self, name: str) -> None:
        self.send(getattr(self, "_msg_" + name.lower())())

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
        present = _SENSORS | (M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
                              if int(self.params.get("EKF2_EV_CTRL")) else 0)
        b = self.sim.battery
        return self.mav.sys_status_encode(
            present, present, present & ~self.sensor_faults, 200, int(b.voltage_v * 1000),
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
        lat0 = math.radians(self.cfg.home_lat_deg)
        lat = self.cfg.home_lat_deg + math.degrees(p_enu[1] / EARTH_RADIUS_M)
        lon = self.cfg.home_lon_deg + math.degrees(p_enu[0] / (EARTH_RADIUS_M * math.cos(lat0)))
        return int(lat * 1e7), int(lon * 1e7), int((self.cfg.home_alt_m + p_enu[2]) * 1000)

    def _msg_home_position(self) -> M.MAVLink_message:
        h = self.sim.home_enu_m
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

    def _msg_local_position_ned(self) -> M.MAVLink_message:
        st = self.sim.state
        return self.mav.local_position_ned_encode(self._boot_ms(), *enu_to_ned(st.p_enu_m),
                                                  *enu_to_ned(st.v_enu_m_s))

    def _msg_global_position_int(self) -> M.MAVLink_message:
        st = self.sim.state
        lat, lon, alt = self._geodetic(st.p_enu_m)
        rel = int((st.p_enu_m[2] - self.sim.home_enu_m[2]) * 1000)
        vn, ve, vd = (int(round(c * 100)) for c in enu_to_ned(st.v_enu_m_s))
        hdg = int(round(math.degrees(yaw_enu_to_ned(self.sim.yaw_enu_rad)) * 100)) % 36000
        return self.mav.global_position_int_encode(self._boot_ms(), lat, lon, alt, rel,
                                                   vn, ve, vd, hdg)


_HANDLERS: dict[str, Callable] = {
    "COMMAND_LONG": MavlinkVehicle._on_command,
    "COMMAND_INT": MavlinkVehicle._on_command,
    "SET_MODE": MavlinkVehicle._on_set_mode,
    "SET_ATTITUDE_TARGET": MavlinkVehicle._on_attitude_target,
    "SET_POSITION_TARGET_LOCAL_NED": MavlinkVehicle._on_position_target,
    "ODOMETRY": MavlinkVehicle._on_vision,
    "VISION_POSITION_ESTIMATE": MavlinkVehicle._on_vision,
    "ATT_POS_MOCAP": MavlinkVehicle._on_vision,
    "PARAM_REQUEST_READ": MavlinkVehicle._on_param_read,
    "PARAM_REQUEST_LIST": MavlinkVehicle._on_param_list,
    "PARAM_SET": MavlinkVehicle._on_param_set,
    "TIMESYNC": MavlinkVehicle._on_timesync,
    "PING": MavlinkVehicle._on_ping,
    "HEARTBEAT": lambda self, msg, t, t_mono: None,
}


class StubWorld:
    """All stub vehicles stepped together in real time at ``physics_hz``.

    The vehicle named ``carrier`` (if any) carries the pad: any other vehicle above its top
    rests on the pad surface and moves with it; a touchdown on the carrier's top outside the
    pad radius is an off-pad crash.
    """

    def __init__(self, configs: list[StubVehicleConfig], physics_hz: float = 200.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.vehicles = [MavlinkVehicle(c, clock) for c in configs]
        self.physics_dt_s = 1.0 / physics_hz
        self._clock = clock
        self._task: asyncio.Task | None = None
        self._t0 = clock()
        self._sim_t = 0.0
        self.overruns = 0  # ticks where the loop could not keep real time
        # simulated time skipped on those ticks: while the loop is that far behind, the world
        # runs in slow motion against the wall clock, which no real vehicle does; a flight
        # flown through it says little about the app (aaal dry-run warns)
        self.dropped_s = 0.0
        # Zenoh pose/camera publishing (sim_stub.world_streams.ZenohStreams), if attached
        self.streams = None

    def true_poses(self) -> list[TruePose]:
        """Every vehicle's true pose now (and the carrier's pad), stamped on the monotonic clock."""
        t = self._t0 + self._sim_t
        out = [TruePose(v.cfg.name, t, v.sim.state.p_enu_m.copy(), v.sim.state.q_wxyz.copy(),
                        v.sim.state.v_enu_m_s.copy()) for v in self.vehicles]
        with contextlib.suppress(KeyError):
            c = self.vehicle("carrier")
            out.append(pad_pose(c.sim.state.p_enu_m, c.sim.state.q_wxyz, c.sim.state.v_enu_m_s,
                                c.cfg.pad_height_m, t))
        return out

    def vehicle(self, name: str) -> MavlinkVehicle:
        for v in self.vehicles:
            if v.cfg.name == name:
                return v
        raise KeyError(f"no stub vehicle named {name!r}")

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        for v in self.vehicles:
            await loop.create_datagram_endpoint(
                lambda v=v: v, local_addr=(v.cfg.bind_host, v.cfg.bind_port),
                family=socket.AF_INET)
        self._t0 = self._clock()
        for v in self.vehicles:
            v._t0 = self._t0
        self._task = asyncio.create_task(self._run(), name="stub-world")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for v in self.vehicles:
            if v.transport is not None:
                v.transport.close()

    async def __aenter__(self) -> StubWorld:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    def surface_under(self, v: MavlinkVehicle) -> tuple[Ground, float | None]:
        """The surface under ``v`` and, when it is the carrier's top, the distance to the pad."""
        try:
            carrier = self.vehicle("carrier")
        except KeyError:
            carrier = None
        if carrier is not None and carrier is not v:
            c = carrier.sim.state
            pad_z = float(c.p_enu_m[2]) + carrier.cfg.pad_height_m
            d = float(np.hypot(*(v.sim.state.p_enu_m[:2] - c.p_enu_m[:2])))
            if d < carrier.cfg.top_radius_m and v.sim.state.p_enu_m[2] >= pad_z - 0.05:
                return Ground(pad_z, c.v_enu_m_s.copy()), d
        return Ground(0.0), None

    def step(self, t_s: float, dt_s: float) -> None:
        """One physics step of every vehicle (carrier first: the pad moves, then who rests)."""
        order = sorted(self.vehicles, key=lambda v: v.cfg.name != "carrier")
        for v in order:
            ground, d_pad = self.surface_under(v)
            v.sim.step(t_s, dt_s, ground)
            if v.sim.quad.touchdown is not None and d_pad is not None:
                carrier = self.vehicle("carrier")
                if d_pad > carrier.cfg.pad_radius_m:
                    v.sim.report_crash(t_s, f"off-pad touchdown {d_pad:.2f} m from pad centre")

    async def _run(self) -> None:
        dt = self.physics_dt_s
        while True:
            now = self._clock() - self._t0
            n = 0
            while self._sim_t + dt <= now:
                self._sim_t += dt
                self.step(self._sim_t, dt)
                n += 1
                if n > 20:  # far behind (CPU starved): drop time rather than spiral
                    self.overruns += 1
                    self.dropped_s += now - self._sim_t
                    self._sim_t = now
                    break
            for v in self.vehicles:
                v.send_due(now)
            if self.streams is not None:
                self.streams.tick(self._t0 + now, self.true_poses())
            await asyncio.sleep(max(0.0, self._sim_t + dt - (self._clock() - self._t0)))


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody uses now (bind to 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def default_configs(n: int = 1, base_port: int = 14540) -> list[StubVehicleConfig]:
    """Follower (system 1, port ``base_port``) and, for ``n == 2``, carrier (system 2, +1).

    The carrier starts 1.5 m east of the follower so both can take off from the floor.
    """
    cfgs = [StubVehicleConfig(name="follower", system_id=1, gcs_port=base_port)]
    if n >= 2:
        cfgs.append(StubVehicleConfig(name="carrier", system_id=2, gcs_port=base_port + 1,
                                      p0_enu_m=(1.5, 0.0, 0.0),
                                      quad=QuadrotorParams(mass_kg=2.0)))
    return cfgs


@contextlib.asynccontextmanager
async def running_stub(configs: list[StubVehicleConfig] | None = None, *, vehicles: int = 1,
                       physics_hz: float = 200.0, params: dict[str, float] | None = None
                       ) -> AsyncIterator[StubWorld]:
    """Start a stub world in this event loop on free ports; stop it on exit.

    Without ``configs``: ``vehicles`` default vehicles, each sending to its own free port.
    ``params`` are PX4 parameter overrides for every vehicle.
    """
    if configs is None:
        configs = [dataclasses.replace(c, gcs_port=free_udp_port())
                   for c in default_configs(vehicles)]
    if params:
        configs = [dataclasses.replace(c, param_overrides=(*c.param_overrides, *params.items()))
                   for c in configs]
    world = StubWorld(configs, physics_hz=physics_hz)
    await world.start()
    try:
        yield world
    finally:
        await world.stop()
