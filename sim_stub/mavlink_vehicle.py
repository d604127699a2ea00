"""The stub vehicle on the wire: MAVLink 2 over UDP, answering like PX4 SITL, flown by MAVSDK.

Each vehicle is a :class:`MavlinkVehicle` (an asyncio datagram endpoint bound on loopback) that
sends to the port its ground side listens on, as PX4 SITL does: MAVSDK connects with
``udpin://127.0.0.1:<gcs_port>`` and answers to the stub's source address. This module decodes
what arrives (setpoints, commands, parameters, time sync) and hands it to the simulated PX4
(:class:`sim_stub.px4_vehicle.Px4Vehicle`); what it streams back is
:mod:`sim_stub.mavlink_telemetry`; the world that steps the vehicles is :mod:`sim_stub.world`.

Conversions NED/FRD ↔ ENU/FLU go through :mod:`mocap.base.frames` only; inside, everything is the
project's ENU/FLU SI. Times recorded for tests (:class:`Recorder`) are ``time.monotonic()`` at
receipt, the same clock the app and MAVSDK callers read, so latencies can be measured.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mocap.base.frames import ned_to_enu, quat_ned_frd_to_enu_flu, yaw_ned_to_enu
from mocap.base.px4_modes import unpack_custom_mode
from sim_stub.mavlink_telemetry import DEFAULT_RATES_HZ, MSG_NAMES, SENSOR_BITS, Px4Telemetry
from sim_stub.params import ParamError, ParamStore, decode_value, encode_value
from sim_stub.position_controller import PositionSetpoint
from sim_stub.px4_estimator import GeoOrigin
from sim_stub.px4_modes import FlightMode, mode_from_main_sub
from sim_stub.px4_vehicle import AttitudeTarget, CmdResult, Px4Vehicle
from sim_stub.vehicle_config import StubVehicleConfig

M = mavlink
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM p2: force (PX4 kill when disarming)

# ATTITUDE_TARGET_TYPEMASK bits (named here: not all pymavlink versions define them all).
_THRUST_BODY_SET = 32
_THROTTLE_IGNORE = 64
_ATT_IGNORE = 128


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



class MavlinkVehicle(Px4Telemetry, asyncio.DatagramProtocol):
    """One PX4-like vehicle on UDP. Use through :class:`StubWorld`."""

    def __init__(self, cfg: StubVehicleConfig, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.cfg = cfg
        self._clock = clock
        self._t0 = clock()
        self.params = ParamStore(overrides={"MAV_SYS_ID": cfg.system_id,
                                            **dict(cfg.param_overrides)})
        self.sim = Px4Vehicle(quad_params=cfg.quad, params=self.params, rules=cfg.rules,
                              p0_enu_m=cfg.p0_enu_m, yaw0_rad=cfg.yaw0_rad, gps=cfg.gps,
                              gps_origin=GeoOrigin(cfg.home_lat_deg, cfg.home_lon_deg,
                                                   cfg.home_alt_m))
        self.recorder = Recorder()
        self.mav = M.MAVLink(_Tx(self), srcSystem=cfg.system_id,
                             srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.transport: asyncio.DatagramTransport | None = None
        self._rx_sock: socket.socket | None = None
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
        return f"udpin://{self.cfg.gcs_host}:{self.cfg.gcs_port}"  # where the stub sends

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def connection_lost(self, exc: Exception | None) -> None:
        if self._rx_sock is not None:
            self._rx_sock.close()
            self._rx_sock = None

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
    def drain_socket(self, max_datagrams: int = 1000) -> int:
        """Read every datagram already waiting on the socket (non-blocking); returns how many.

        PX4's receiver thread takes each message as it arrives; the world calls this before
        stepping so that a stall of this process does not reorder messages and physics."""
        if self.transport is None or self.transport.is_closing():
            return 0
        if self._rx_sock is None:  # a duplicate of the transport's socket, non-blocking
            ts = self.transport.get_extra_info("socket")
            self._rx_sock = socket.fromfd(ts.fileno(), ts.family, ts.type)
            self._rx_sock.setblocking(False)
        sock = self._rx_sock
        n = 0
        while sock is not None and n < max_datagrams:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on the socket: skip it
                continue
            self.datagram_received(data, addr)
            n += 1
        return n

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
        self.send_statustexts()  # a refusal's reasons right after its ack, as PX4 sends them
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
            name = MSG_NAMES.get(int(p[0]))
            if name is None or name == "AUTOPILOT_VERSION":
                return CmdResult.DENIED, f"no stream for message {int(p[0])}"
            us = p[1]
            self.rates_hz[name] = (DEFAULT_RATES_HZ[name] if us == 0
                                   else 0.0 if us < 0 else 1e6 / us)
            self._next_due[name] = 0.0
            return CmdResult.ACCEPTED, ""
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            name = MSG_NAMES.get(int(p[0]))
            if name is None:
                return CmdResult.DENIED, f"cannot send message {int(p[0])}"
            if not self._send_named(name):  # e.g. HOME_POSITION before a home exists
                return CmdResult.FAILED, f"{name} not available"
            return CmdResult.ACCEPTED, ""
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_named("AUTOPILOT_VERSION")
            return CmdResult.ACCEPTED, ""
        self.recorder.counts["UNSUPPORTED_COMMAND"] += 1
        return CmdResult.UNSUPPORTED, f"command {cmd}"

    def _on_set_mode(self, msg, t: float, t_mono: float) -> None:
        mode = mode_from_main_sub(*unpack_custom_mode(msg.custom_mode))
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
        """External vision, routed as PX4's mavlink_receiver does: VISION_POSITION_ESTIMATE and
        ODOMETRY in LOCAL_NED/LOCAL_FRD from a vision/VIO/unknown estimator reach EKF2
        (vehicle_visual_odometry); ODOMETRY in any other frame is dropped ("Local frame not
        supported"), from a MOCAP estimator and ATT_POS_MOCAP go to vehicle_mocap_odometry,
        which EKF2 does not read."""
        self.recorder.vision.append(Received(t_mono, msg.get_type(), msg.to_dict()))
        kind = msg.get_type()
        if kind == "ODOMETRY":
            if msg.frame_id not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD):
                self.recorder.counts["EV_FRAME_UNSUPPORTED"] += 1
                return
            if msg.estimator_type not in (M.MAV_ESTIMATOR_TYPE_VISION, M.MAV_ESTIMATOR_TYPE_VIO,
                                          M.MAV_ESTIMATOR_TYPE_UNKNOWN):
                self.recorder.counts["EV_NOT_FOR_EKF2"] += 1
                return
        elif kind != "VISION_POSITION_ESTIMATE":  # ATT_POS_MOCAP
            self.recorder.counts["EV_NOT_FOR_EKF2"] += 1
            return
        # received "now" on the simulated PX4's own clock (the physics time): the mocap stamps
        # its poses with the physics step they show, so a world running behind the wall clock
        # (CPU starved) must not turn that backlog into a position error
        self.sim.ev_sample(self.sim.t_s, ned_to_enu(np.array([msg.x, msg.y, msg.z],
                                                             dtype=float)))

    def _on_set_gps_global_origin(self, msg, t: float, t_mono: float) -> None:
        """SET_GPS_GLOBAL_ORIGIN → EKF2's origin; PX4 answers with GPS_GLOBAL_ORIGIN."""
        ok, _ = self.sim.set_gps_global_origin(
            t, GeoOrigin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3))
        if ok:
            self._send_named("GPS_GLOBAL_ORIGIN")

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


_HANDLERS: dict[str, Callable] = {
    "COMMAND_LONG": MavlinkVehicle._on_command,
    "COMMAND_INT": MavlinkVehicle._on_command,
    "SET_MODE": MavlinkVehicle._on_set_mode,
    "SET_ATTITUDE_TARGET": MavlinkVehicle._on_attitude_target,
    "SET_POSITION_TARGET_LOCAL_NED": MavlinkVehicle._on_position_target,
    "ODOMETRY": MavlinkVehicle._on_vision,
    "VISION_POSITION_ESTIMATE": MavlinkVehicle._on_vision,
    "ATT_POS_MOCAP": MavlinkVehicle._on_vision,
    "SET_GPS_GLOBAL_ORIGIN": MavlinkVehicle._on_set_gps_global_origin,
    "PARAM_REQUEST_READ": MavlinkVehicle._on_param_read,
    "PARAM_REQUEST_LIST": MavlinkVehicle._on_param_list,
    "PARAM_SET": MavlinkVehicle._on_param_set,
    "TIMESYNC": MavlinkVehicle._on_timesync,
    "PING": MavlinkVehicle._on_ping,
    "HEARTBEAT": lambda self, msg, t, t_mono: None,
}
