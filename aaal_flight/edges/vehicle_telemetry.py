"""The vehicle link's telemetry: the latest state PX4 reports, and the tasks that keep it.

Position and attitude come raw (``mavlink_direct``) for their ``time_boot_ms`` and their sender's
ids (only the configured autopilot's are taken); the rest comes through MAVSDK's telemetry
plugin. Frames are converted here, NED/FRD → ENU/FLU, through ``mocap.base.frames``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from aaal_flight.core.types import FollowerState
from aaal_flight.edges.mavsdk_io import VehicleLinkError, bounded
from mocap.base.frames import ned_to_enu, quat_ned_frd_to_enu_flu

_log = logging.getLogger("aaal.mavsdk")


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
    t_heartbeat_s: float | None = None  # last HEARTBEAT of the configured autopilot (raw)
    t_flight_mode_s: float | None = None  # last flight-mode update from MAVSDK's telemetry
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


class TelemetryStreams:
    """The telemetry half of :class:`~aaal_flight.edges.vehicle_link.VehicleLink` (a mixin: it
    uses the link's ``cfg``, ``clock``, ``system``, ``telemetry``, counters and task list)."""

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
                t.t_flight_mode_s = self.clock()

        async def heartbeat():
            # raw, for the sender's ids: the autopilot's own heartbeat, not any on the link
            async for m in self._direct.subscribe_message("HEARTBEAT"):
                if m.system_id == self.cfg.system_id and m.component_id == self.cfg.component_id:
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

        for fn in (pos_vel, attitude, armed, in_air, mode, heartbeat, landed, battery, health,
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

