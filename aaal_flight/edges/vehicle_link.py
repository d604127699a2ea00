"""The MAVSDK link to PX4: connect, check, configure, arm, take off, offboard attitude + thrust.

The one place where the app speaks MAVLink (through the native asyncio MAVSDK ≥ 4.1 binding,
no mavsdk_server). Frames are converted here and only here, through ``mocap.base.frames``:
telemetry NED/FRD → ENU/FLU on the way in, the planned attitude ENU/FLU → NED/FRD on the way out.

Attitude setpoints go out as SET_ATTITUDE_TARGET with the quaternion (``mavlink_direct``), not
through MAVSDK's Offboard plugin, for two reasons:

* the Offboard plugin takes Euler angles in degrees, singular near ±90° pitch and lossy at
  large tilts, while R_p is a quaternion;
* the Offboard plugin resends the last setpoint at 20 Hz by itself (MAVSDK-Python #374, #741),
  so a frozen or crashed Python loop would keep PX4 flying the last attitude forever. With
  our own messages, a loop that stops sending stops the stream, and PX4's own offboard-loss
  failsafe (COM_OF_LOSS_T → COM_OBL_RC_ACT) takes over. A killed process leaves nothing
  streaming either.

Offboard mode is entered with DO_SET_MODE (custom main mode OFFBOARD) after a stream of
setpoints, as PX4 requires.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

from aaal_flight.core.types import FollowerState
from aaal_flight.edges.vehicle_clock import VehicleClock
from mocap.base.frames import ned_to_enu, quat_enu_flu_to_ned_frd, quat_ned_frd_to_enu_flu
from mocap.base.px4_modes import (
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    AutoSubMode,
    MainMode,
)
from mocap.base.tomlconf import bounds, positive

# SET_ATTITUDE_TARGET type_mask: ignore body roll, pitch and yaw rates
ATTITUDE_TARGET_IGNORE_RATES = 1 | 2 | 4
MAV_RESULT_ACCEPTED = 0
MAV_CMD_DO_FLIGHTTERMINATION = 185


_log = logging.getLogger("aaal.mavsdk")
_mavsdk_logs_routed = False


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to Python logging (``aaal.mavsdk``) instead of stderr, so
    its per-connection debug chatter does not bury the app's output; warnings and errors keep
    their level and show wherever logging is configured to show them."""
    global _mavsdk_logs_routed
    if _mavsdk_logs_routed:
        return
    from mavsdk.logging import LogLevel, log_subscribe

    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
              LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}

    def handler(level, message, file, line) -> bool:
        _log.log(levels.get(level, logging.INFO), "%s", message)
        return True  # handled: MAVSDK prints nothing itself

    log_subscribe(handler)
    _mavsdk_logs_routed = True


async def set_gps_global_origin(system, target_system: int, lat_deg: float, lon_deg: float,
                                alt_m: float) -> None:
    """SET_GPS_GLOBAL_ORIGIN: gives an indoor PX4 (no GNSS) the global origin of its local frame,
    so that it has a global position and a home (PX4 answers with GPS_GLOBAL_ORIGIN). MAVSDK has
    no plugin call for it: sent raw through MavlinkDirect."""
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.plugins.mavlink_direct import MavlinkMessage
    fields = {"target_system": int(target_system), "latitude": int(round(lat_deg * 1e7)),
              "longitude": int(round(lon_deg * 1e7)), "altitude": int(round(alt_m * 1000)),
              "time_usec": 0}
    msg = MavlinkMessage(message_name="SET_GPS_GLOBAL_ORIGIN", target_system_id=target_system,
                         target_component_id=1, fields_json=json.dumps(fields))
    await MavlinkDirectAsync(system).send_message(msg)



async def bounded(awaitable, timeout_s: float):
    """``await awaitable`` for at most ``timeout_s``, then :class:`TimeoutError` — without
    waiting for its cancellation to finish. ``asyncio.wait_for`` waits for that, and a MAVSDK
    call whose native side never answers does not finish cancelling: a flight hung for good
    on a disarm after touchdown (seen in the suite under load). The abandoned call is
    cancelled and left to end on its own."""
    task = asyncio.ensure_future(awaitable)
    done, _ = await asyncio.wait({task}, timeout=timeout_s)
    if not done:
        task.cancel()
        task.add_done_callback(_quiet)
        raise TimeoutError(f"no answer within {timeout_s:g} s")
    return task.result()


def _quiet(task: asyncio.Future) -> None:
    """Retrieve an abandoned call's outcome so asyncio does not log it as never retrieved."""
    if not task.cancelled():
        task.exception()

class VehicleLinkError(RuntimeError):
    """The vehicle could not be reached, refused a command, or failed a check."""


@dataclass(frozen=True)
class PX4Params:
    """PX4 parameters the flight depends on: set before arming, read back and checked."""

    com_of_loss_t_s: float = field(default=0.5, metadata=bounds(0.1, 5.0))
    # COM_OBL_RC_ACT: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold
    com_obl_rc_act: int = field(default=4, metadata=bounds(0, 7))
    # Check the controller's hover-thrust model against PX4's MPC_THR_HOVER (0: do not check).
    thr_hover_tolerance: float = field(default=0.1, metadata=bounds(0.0, 1.0))


@dataclass(frozen=True)
class VehicleLinkConfig:
    url: str = "udpin://0.0.0.0:14540"
    connect_timeout_s: float = field(default=10.0, metadata=positive())
    health_timeout_s: float = field(default=15.0, metadata=positive())
    command_timeout_s: float = field(default=5.0, metadata=positive())
    telemetry_rate_hz: float = field(default=50.0, metadata=bounds(1.0, 500.0))
    params: PX4Params = field(default_factory=PX4Params)
    arm: Literal["app", "operator"] = "app"
    takeoff_altitude_m: float = field(default=1.5, metadata=bounds(0.3, 20.0))
    # PX4 wants a setpoint stream before it enters offboard; the stub asks for 1 s of it
    # measured on its own clock, so exactly 1 s here lost the race under load (a dry run in the
    # full suite was refused with MAV_RESULT 2): keep a margin over what the vehicle requires
    offboard_prestream_s: float = field(default=1.5, metadata=bounds(1.1, 5.0))
    # at q = 2: "disarm" (the follower rests on the pad), "land" (PX4 land mode) or "hold"
    on_landed: Literal["disarm", "land", "hold"] = "disarm"
    # The vehicle's MAVLink ids (PX4's MAV_SYS_ID, and MAV_COMP_ID_AUTOPILOT1 = 1): only this
    # autopilot is connected to, and telemetry from any other system or component (compid 0
    # included) is ignored and counted, never obeyed.
    # A KILL that PX4 refused (after retries) escalates to flight termination only if allowed.
    flight_termination: bool = False
    system_id: int = field(default=1, metadata=bounds(1, 255))
    component_id: int = field(default=1, metadata=bounds(1, 255))


@dataclass
class Telemetry:
    """Latest vehicle telemetry, with the monotonic time each part was received."""

    p_enu_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    v_enu_m_s: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    q_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    t_position_s: float | None = None
    t_attitude_s: float | None = None
    armed: bool = False
    in_air: bool = False
    flight_mode: str = "UNKNOWN"
    landed_state: str = "UNKNOWN"
    battery_frac: float = math.nan
    health_all_ok: bool = False  # MAVSDK's: never true indoors (needs GPS and home)
    armable: bool = False        # SYS_STATUS PREARM_CHECK: PX4 could arm in its current mode
    home_ok: bool = False        # a HOME_POSITION was received
    connected: bool = False
    t_heartbeat_s: float | None = None
    # PX4's last STATUSTEXTs (pre-arm failures, failsafes), newest last
    status_texts: deque = field(default_factory=lambda: deque(maxlen=20))
    # receive times of external-vision messages seen on this link from another component
    # (an ev-bridge's ODOMETRY, forwarded to us by its router): the EV PX4 gets
    ev_times: deque = field(default_factory=lambda: deque(maxlen=400))
    ev_last_p_ned_m: tuple[float, float, float] | None = None

    def ev_rate_hz(self, now_s: float, window_s: float = 1.0) -> float:
        """External-vision messages per second over the last ``window_s``."""
        return sum(1 for t in self.ev_times if now_s - t <= window_s) / window_s

    def follower_state(self, t_s: float) -> FollowerState:
        """The follower state at ``t_s``: the latest position extrapolated with its velocity."""
        dt = 0.0 if self.t_position_s is None else max(0.0, t_s - self.t_position_s)
        dt = min(dt, 0.1)  # never extrapolate far: stale data is the watchdog's business
        return FollowerState(t_s=t_s, p_enu_m=self.p_enu_m + dt * self.v_enu_m_s,
                             v_enu_m_s=self.v_enu_m_s.copy(), q_wxyz=self.q_wxyz.copy())


class VehicleLink:
    """One PX4 vehicle over MAVSDK. Use as ``async with VehicleLink(cfg) as link:``."""

    def __init__(self, cfg: VehicleLinkConfig, clock: Callable[[], float] = time.monotonic,
                 on_position: Callable[[float, np.ndarray, np.ndarray], None] | None = None,
                 on_attitude: Callable[[float, np.ndarray], None] | None = None) -> None:
        """``on_position(t, p_enu, v_enu)`` and ``on_attitude(t, q_enu_flu)`` are called on
        every LOCAL_POSITION_NED and ATTITUDE_QUATERNION, each stamped with the vehicle's
        time_boot_ms mapped onto ``clock`` (the two streams come at their own rates)."""
        self.cfg = cfg
        self.clock = clock
        self.telemetry = Telemetry()
        self.vehicle_clock = VehicleClock()
        self.telemetry_malformed = 0  # raw position/attitude messages that did not parse
        self.telemetry_foreign = 0  # raw position/attitude messages from another sys/compid
        self.foreign_systems: set[int] = set()  # other system ids heard while connecting
        self._on_position = on_position
        self._on_attitude = on_attitude
        self._mavsdk: Mavsdk | None = None
        self.system = None
        self._tasks: list[asyncio.Task] = []
        self._direct = None
        self._target_sys = 1
        self.sent_setpoints = 0

    # -- connection -------------------------------------------------------------------------
    async def __aenter__(self) -> VehicleLink:
        await self.connect()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def connect(self) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        route_mavsdk_logs()
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        self._mavsdk = Mavsdk(cfg)
        try:
            await self._mavsdk.add_any_connection(self.cfg.url)
        except Exception as exc:
            await self.close()
            raise VehicleLinkError(f"cannot open vehicle connection {self.cfg.url!r}: {exc}"
                                   ) from None
        system = await self._expected_autopilot()
        if system is None:
            await self.close()
            others = (f"; heard only system(s) {sorted(self.foreign_systems)}"
                      if self.foreign_systems else "")
            raise VehicleLinkError(f"no PX4 autopilot answered on {self.cfg.url!r} as system "
                                   f"id {self.cfg.system_id} within "
                                   f"{self.cfg.connect_timeout_s:g} s (is the vehicle on, "
                                   f"and the URL the one it sends to?){others}")
        self.system = system
        self._target_sys = self.cfg.system_id
        self._direct = MavlinkDirectAsync(system)
        self.telemetry.connected = True
        await self._start_telemetry()

    async def _expected_autopilot(self):  # -> mavsdk System | None
        """The autopilot with the configured system id (not the first one heard: another
        process on the link could answer first), within ``connect_timeout_s``."""
        assert self._mavsdk is not None
        t_end = self.clock() + self.cfg.connect_timeout_s
        while self.clock() < t_end:
            for system in await self._mavsdk.get_systems():
                sid = await system.get_system_id()
                if sid == self.cfg.system_id and await system.has_autopilot():
                    return system
                self.foreign_systems.add(sid)
            await asyncio.sleep(0.05)
        return None

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks.clear()
        if self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.destroy()  # synchronous in the native binding
            self._mavsdk = None

    # -- telemetry --------------------------------------------------------------------------
    async def _start_telemetry(self) -> None:
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
        tel = TelemetryAsync(self.system)
        self._tel = tel
        rate = self.cfg.telemetry_rate_hz
        for setter in (tel.set_rate_position_velocity_ned, tel.set_rate_attitude_quaternion):
            with contextlib.suppress(Exception):  # a vehicle may refuse; the defaults then apply
                await bounded(setter(rate), self.cfg.command_timeout_s)
        t = self.telemetry

        # Position and attitude come raw (mavlink_direct) for their time_boot_ms: the history
        # a camera image is placed with needs each sample at its estimator time, not at its
        # arrival (vehicle_clock.py). The values are those MAVSDK's telemetry would give.
        clock = self.vehicle_clock

        def fields(m, names: tuple[str, ...]) -> list[float] | None:
            """The named fields of a raw message from the autopilot, or None (counted) when it
            comes from another system or component or does not parse: one bad message must not
            end the stream (a dead telemetry task would only show as TELEMETRY_LOST, with no
            why). Compid 0 used to be taken: one spoofed LOCAL_POSITION_NED outside the fence
            latched LAND."""
            if m.system_id != self.cfg.system_id or m.component_id != self.cfg.component_id:
                self.telemetry_foreign += 1
                return None
            try:
                f = json.loads(m.fields_json)
                # a NaN field may come as null: it stays NaN (the checks below see it)
                return [math.nan if f[k] is None else float(f[k]) for k in names]
            except (ValueError, TypeError, KeyError) as exc:
                self.telemetry_malformed += 1
                if self.telemetry_malformed == 1:
                    _log.warning("malformed %s from the vehicle (%s): %.200s", m.message_name,
                                 exc, m.fields_json)
                return None

        async def pos_vel():
            names = ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz")
            async for m in self._direct.subscribe_message("LOCAL_POSITION_NED"):
                now = self.clock()
                f = fields(m, names)
                if f is None:
                    continue
                p = ned_to_enu(np.array(f[1:4]))
                v = ned_to_enu(np.array(f[4:7]))
                # a NaN state reaches the supervisor at once (STATE_INVALID), as MAVSDK's did
                t.p_enu_m, t.v_enu_m_s, t.t_position_s = p, v, now
                if np.all(np.isfinite(p)) and np.all(np.isfinite(v)) \
                        and self._on_position is not None:
                    self._on_position(clock.to_local(f[0] / 1000.0, now), p, v)

        async def attitude():
            names = ("time_boot_ms", "q1", "q2", "q3", "q4")
            async for m in self._direct.subscribe_message("ATTITUDE_QUATERNION"):
                now = self.clock()
                f = fields(m, names)
                if f is None:
                    continue
                qq = np.array(f[1:5])
                if np.all(np.isfinite(qq)) and float(qq @ qq) > 0.5:
                    t.q_wxyz = quat_ned_frd_to_enu_flu(qq)
                    t.t_attitude_s = now
                    if self._on_attitude is not None:
                        self._on_attitude(clock.to_local(f[0] / 1000.0, now), t.q_wxyz)

        async def armed():
            async for a in tel.subscribe_armed():
                t.armed = bool(a)

        async def in_air():
            async for a in tel.subscribe_in_air():
                t.in_air = bool(a)

        async def mode():
            async for m in tel.subscribe_flight_mode():
                t.flight_mode = m.name
                t.t_heartbeat_s = self.clock()

        async def landed():
            async for s in tel.subscribe_landed_state():
                t.landed_state = s.name

        async def battery():
            async for b in tel.subscribe_battery():
                pct = float(b.remaining_percent)
                t.battery_frac = pct / 100.0 if math.isfinite(pct) else math.nan

        async def health():
            async for ok in tel.subscribe_health_all_ok():
                t.health_all_ok = bool(ok)

        async def health_detail():
            async for h in tel.subscribe_health():
                t.armable = bool(h.is_armable)
                t.home_ok = t.home_ok or bool(h.is_home_position_ok)

        async def status_text():
            async for s in tel.subscribe_status_text():
                t.status_texts.append(str(s.text))

        async def ev_seen():
            names = ("x", "y", "z")
            async for m in self._direct.subscribe_message("ODOMETRY"):
                if m.component_id in (0, 1):  # from the autopilot itself: not EV
                    continue
                try:
                    f = json.loads(m.fields_json)
                    p = tuple(float(f[k]) for k in names)
                except (ValueError, TypeError, KeyError):
                    self.telemetry_malformed += 1
                    continue
                t.ev_times.append(self.clock())
                t.ev_last_p_ned_m = p

        async def connected():
            async for c in self.system.is_connected_state():
                t.connected = bool(c)

        for fn in (pos_vel, attitude, armed, in_air, mode, landed, battery, health,
                   health_detail, status_text, ev_seen, connected):
            self._tasks.append(asyncio.create_task(fn(), name=f"telemetry-{fn.__name__}"))

    def telemetry_tasks_alive(self) -> bool:
        """True while every telemetry task still runs (each ends only by failing or cancel)."""
        return bool(self._tasks) and not any(task.done() for task in self._tasks)

    async def wait_until(self, cond: Callable[[], bool], timeout_s: float, what: str,
                         missing: Callable[[], str] | None = None) -> None:
        """Wait for ``cond()``; on timeout the error names ``what`` and, from ``missing()``,
        what is still missing (and PX4's last STATUSTEXT, which usually says why)."""
        t0 = self.clock()
        while not cond():
            if self.clock() - t0 > timeout_s:
                why = f": {missing()}" if missing is not None else ""
                px4 = (f" (PX4 said: {self.telemetry.status_texts[-1]!r})"
                       if self.telemetry.status_texts else "")
                raise VehicleLinkError(f"timed out after {timeout_s:g} s waiting for {what}"
                                       f"{why}{px4}")
            await asyncio.sleep(0.02)

    def position_fresh(self, max_age_s: float = 0.5) -> bool:
        """PX4 sends LOCAL_POSITION_NED only while its local position is valid."""
        t = self.telemetry.t_position_s
        return t is not None and self.clock() - t <= max_age_s \
            and bool(np.all(np.isfinite(self.telemetry.p_enu_m)))

    def missing_for_flight(self, need_home: bool) -> str:
        """What PX4 still lacks for the app's flight (empty when nothing), in words."""
        t = self.telemetry
        out = []
        if not self.position_fresh():
            out.append("a local position (no fresh LOCAL_POSITION_NED: indoors, is EKF2 fusing "
                       "the external vision?)")
        if need_home and not t.home_ok:
            out.append("a home position (indoors: set the origin, SET_GPS_GLOBAL_ORIGIN)")
        if not t.armable:
            out.append("PX4's pre-arm checks (SYS_STATUS PREARM_CHECK not set)")
        return "; ".join(out)

    async def wait_healthy(self, need_home: bool = True) -> None:
        """Wait until PX4 has what a flight needs: a local position, a home (for Hold/RTL),
        passing pre-arm checks. Not MAVSDK's ``health_all_ok``: that also wants a global
        position from GPS and is never true indoors (MAVSDK issues #538, #784)."""
        await self.wait_until(lambda: not self.missing_for_flight(need_home),
                              self.cfg.health_timeout_s, "the vehicle to be ready to fly",
                              lambda: "missing " + self.missing_for_flight(need_home))

    # -- parameters -------------------------------------------------------------------------
    async def read_params(self, names: tuple[str, ...]) -> dict[str, float]:
        """Current values of PX4 parameters (float or int, read as PX4 declares them); a name
        PX4 does not answer for is left out."""
        from mavsdk.asyncio.plugins.param import ParamAsync
        param = ParamAsync(self.system)
        out: dict[str, float] = {}
        for name in names:
            for getter in (param.get_param_float, param.get_param_int):
                try:
                    out[name] = float(await bounded(getter(name),
                                                             self.cfg.command_timeout_s))
                    break
                except Exception:  # noqa: BLE001 - wrong type or no answer: try the other
                    continue
        return out

    async def configure_params(self, hover_thrust_norm: float) -> dict[str, float]:
        """Set the failsafe parameters the flight relies on, read them back, check the hover
        thrust against the controller's model. Returns what was read."""
        from mavsdk.asyncio.plugins.param import ParamAsync
        param = ParamAsync(self.system)
        p = self.cfg.params
        timeout = self.cfg.command_timeout_s
        try:
            await bounded(param.set_param_float("COM_OF_LOSS_T", p.com_of_loss_t_s),
                                   timeout)
            await bounded(param.set_param_int("COM_OBL_RC_ACT", p.com_obl_rc_act),
                                   timeout)
            read = {
                "COM_OF_LOSS_T": await bounded(
                    param.get_param_float("COM_OF_LOSS_T"), timeout),
                "COM_OBL_RC_ACT": float(await bounded(
                    param.get_param_int("COM_OBL_RC_ACT"), timeout)),
                "MPC_THR_HOVER": await bounded(
                    param.get_param_float("MPC_THR_HOVER"), timeout),
            }
        except Exception as exc:  # noqa: BLE001 - any failure here stops the flight
            raise VehicleLinkError(f"PX4 parameters could not be set or read: {exc!r}") from None
        if not math.isclose(read["COM_OF_LOSS_T"], p.com_of_loss_t_s, abs_tol=1e-3) \
                or int(read["COM_OBL_RC_ACT"]) != p.com_obl_rc_act:
            raise VehicleLinkError(f"PX4 did not keep the failsafe parameters: read {read}")
        if p.thr_hover_tolerance > 0 and \
                abs(read["MPC_THR_HOVER"] - hover_thrust_norm) > p.thr_hover_tolerance:
            raise VehicleLinkError(
                f"PX4 MPC_THR_HOVER = {read['MPC_THR_HOVER']:.3f} but the controller's "
                f"vehicle.hover_thrust_norm = {hover_thrust_norm:.3f} (tolerance "
                f"{p.thr_hover_tolerance:g}): fix the flight config")
        return read

    # -- commands ---------------------------------------------------------------------------
    async def _command_long(self, command: int, *params: float) -> int:
        from mavsdk.plugins.mavlink_direct import MavlinkMessage
        p = list(params) + [0.0] * (7 - len(params))
        fields = {"target_system": self._target_sys, "target_component": 1,
                  "command": command, "confirmation": 0}
        fields.update({f"param{i + 1}": float(v) for i, v in enumerate(p)})
        msg = MavlinkMessage(message_name="COMMAND_LONG", target_system_id=self._target_sys,
                             target_component_id=1, fields_json=json.dumps(fields))
        try:
            ack = await bounded(self._direct.send_command(msg),
                                         self.cfg.command_timeout_s)
        except TimeoutError:
            raise VehicleLinkError(f"no COMMAND_ACK for command {command} within "
                                   f"{self.cfg.command_timeout_s:g} s") from None
        except Exception as exc:  # noqa: BLE001 - MavlinkDirectError (TIMEOUT, NO_SYSTEM …)
            raise VehicleLinkError(f"command {command} failed: {exc}") from None
        try:
            return int(json.loads(ack.fields_json)["result"])
        except (ValueError, KeyError, TypeError):
            raise VehicleLinkError(f"no COMMAND_ACK for command {command}") from None

    async def _action(self, name: str) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        action = ActionAsync(self.system)
        try:
            await bounded(getattr(action, name)(), self.cfg.command_timeout_s)
        except Exception as exc:  # noqa: BLE001 - MAVSDK raises ActionError and timeouts
            raise VehicleLinkError(f"vehicle refused {name}: {exc}") from None

    async def arm(self) -> None:
        await self._action("arm")

    async def takeoff(self, altitude_m: float | None = None) -> None:
        from mavsdk.asyncio.plugins.action import ActionAsync
        action = ActionAsync(self.system)
        alt = self.cfg.takeoff_altitude_m if altitude_m is None else altitude_m
        with contextlib.suppress(Exception):
            await bounded(action.set_takeoff_altitude(alt), self.cfg.command_timeout_s)
        await self._action("takeoff")

    async def land(self) -> None:
        await self._action("land")

    async def hold(self) -> None:
        result = await self._command_long(MAV_CMD_DO_SET_MODE,
                                          MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128,
                                          MainMode.AUTO, AutoSubMode.LOITER)
        if result != MAV_RESULT_ACCEPTED:
            raise VehicleLinkError(f"vehicle refused hold (MAV_RESULT {result})")

    def hold_nowait(self) -> None:
        """DO_SET_MODE hold, fire-and-forget: callable from any thread, needs no event loop.

        For the loop watchdog: when the control loop is frozen nothing may wait on it."""
        self._auto_mode_nowait(AutoSubMode.LOITER)

    def land_nowait(self) -> None:
        """DO_SET_MODE land, fire-and-forget, from any thread: the loop watchdog's escalation
        when the loop stays frozen (PX4 is in hold by then, out of offboard, so its
        COM_OF_LOSS_T failsafe no longer applies)."""
        self._auto_mode_nowait(AutoSubMode.LAND)

    def _auto_mode_nowait(self, sub_mode: AutoSubMode) -> None:
        from mavsdk.plugins.mavlink_direct import MavlinkMessage
        fields = {"target_system": self._target_sys, "target_component": 1,
                  "command": MAV_CMD_DO_SET_MODE, "confirmation": 0,
                  "param1": float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128),
                  "param2": float(MainMode.AUTO), "param3": float(sub_mode),
                  "param4": 0.0, "param5": 0.0, "param6": 0.0, "param7": 0.0}
        msg = MavlinkMessage(message_name="COMMAND_LONG", target_system_id=self._target_sys,
                             target_component_id=1, fields_json=json.dumps(fields))
        if self._direct is not None:
            self._direct._plugin.send_message(msg)

    async def disarm(self) -> None:
        await self._action("disarm")

    async def kill(self) -> None:
        """MAVSDK's kill: MAV_CMD_COMPONENT_ARM_DISARM with the force magic (21196), i.e. a
        forced disarm: the motors stop at once, in the air too. Not flight termination."""
        await self._action("kill")

    async def terminate(self) -> None:
        """MAV_CMD_DO_FLIGHTTERMINATION (185, param1 = 1): PX4's flight termination (motors off,
        parachute if fitted; not reversible in flight). Only where the config allows it."""
        result = await self._command_long(MAV_CMD_DO_FLIGHTTERMINATION, 1.0)
        if result != MAV_RESULT_ACCEPTED:
            raise VehicleLinkError(f"vehicle refused flight termination (MAV_RESULT {result})")

    async def request_offboard(self) -> None:
        """DO_SET_MODE OFFBOARD, raising :class:`VehicleLinkError` unless PX4 accepts it. PX4
        accepts only while setpoints stream (attitude or position): the caller streams first,
        and on until the heartbeat shows OFFBOARD (:meth:`start_offboard` does both)."""
        result = await self._command_long(MAV_CMD_DO_SET_MODE,
                                          MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128,
                                          MainMode.OFFBOARD)
        if result != MAV_RESULT_ACCEPTED:
            raise VehicleLinkError(f"vehicle refused OFFBOARD (MAV_RESULT {result})")

    async def start_offboard(self, setpoint: Callable[[], tuple[np.ndarray, float]]) -> None:
        """Stream ``setpoint()`` (q ENU/FLU, thrust_norm) for the pre-stream time, then switch
        to OFFBOARD and wait until the heartbeat shows it."""
        t_end = self.clock() + self.cfg.offboard_prestream_s
        while self.clock() < t_end:
            self.send_attitude(*setpoint())
            await asyncio.sleep(0.02)
        await self.request_offboard()

        async def keep_streaming_until_offboard():
            t0 = self.clock()
            while self.telemetry.flight_mode != "OFFBOARD":
                if self.clock() - t0 > self.cfg.command_timeout_s:
                    raise VehicleLinkError("vehicle accepted OFFBOARD but its heartbeat does "
                                           f"not show it (mode {self.telemetry.flight_mode})")
                self.send_attitude(*setpoint())
                await asyncio.sleep(0.02)
        await keep_streaming_until_offboard()

    def send_attitude(self, q_enu_flu_wxyz: np.ndarray, thrust_norm: float) -> None:
        """One SET_ATTITUDE_TARGET: R_p (body FLU → world ENU) as PX4's FRD → NED quaternion.

        Not awaited: MAVSDK queues the message; a 100 Hz loop never waits on the network.
        """
        from mavsdk.plugins.mavlink_direct import MavlinkMessage
        q = quat_enu_flu_to_ned_frd(q_enu_flu_wxyz)
        fields = {
            "time_boot_ms": int(self.clock() * 1000) & 0xFFFFFFFF,
            "target_system": self._target_sys, "target_component": 1,
            "type_mask": ATTITUDE_TARGET_IGNORE_RATES,
            "q": [float(q[0]), float(q[1]), float(q[2]), float(q[3])],
            "body_roll_rate": 0.0, "body_pitch_rate": 0.0, "body_yaw_rate": 0.0,
            "thrust": float(thrust_norm), "thrust_body": [0.0, 0.0, 0.0],
        }
        msg = MavlinkMessage(message_name="SET_ATTITUDE_TARGET",
                             target_system_id=self._target_sys, target_component_id=1,
                             fields_json=json.dumps(fields))
        self._direct._plugin.send_message(msg)  # synchronous enqueue in the native binding
        self.sent_setpoints += 1
