"""Carrier flight: fly the carrier's trajectory through PX4 offboard position setpoints.

:func:`fly_carrier` (async): refuse a plan that may not fly (:mod:`aaal_flight.carrier.plan`),
connect, health, failsafe parameters, arm, take off, go to the start point, wait for the start
signal, ramp ω up (no step: seed's circle at 0.6 or 1 rad/s starts at rest), fly, and land on
command or at the end; an abort (operator, geofence, tracking error, stale telemetry) puts the
vehicle in Hold.

Setpoints are SET_POSITION_TARGET_LOCAL_NED with position, velocity and acceleration (feed
forward) and yaw, sent by this loop itself through ``mavlink_direct``: MAVSDK's Offboard plugin
would resend the last setpoint at 20 Hz on its own, so a frozen loop would keep the carrier
flying its last point; without it a frozen loop stops the stream and PX4's offboard-loss
failsafe (COM_OF_LOSS_T → COM_OBL_RC_ACT) takes over. ENU→NED through ``mocap.base.frames`` only.
PX4's local frame is taken as the world (arena) frame, as it is when PX4 fuses the mocap
poses with the arena origin.
"""
from __future__ import annotations

import asyncio
import contextlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aaal_flight.carrier.plan import CarrierFlightConfig, CarrierLimits, validate_trajectory
from aaal_flight.carrier.trajectory import (
    CarrierSchedule,
    default_duration_s,
    start_sample,
    transit,
)
from aaal_flight.edges.vehicle_link import (
    PX4Params,
    VehicleLink,
    VehicleLinkConfig,
    VehicleLinkError,
)
from mocap.base.frames import enu_to_ned, yaw_enu_to_ned
from mocap.scene.trajectory import CarrierConfig
from safety.geofence import check as fence_check

MAV_FRAME_LOCAL_NED = 1
# SET_POSITION_TARGET_LOCAL_NED type_mask: use position, velocity, acceleration and yaw;
# ignore the yaw rate (bit 2048). Bit 512 (force) stays clear: afx..afz are accelerations.
POSITION_TARGET_USE_PVA_YAW = 2048


# ----------------------------------------------------------------------------- flight

@dataclass
class FlightSignals:
    """What the operator (ground link) or the caller asks of the flight; set from any task.

    ``start`` releases the trajectory from the start point (set it at once to fly without
    waiting); ``land`` ends it (ramp down, land); ``abort`` stops it into Hold.
    """

    start: asyncio.Event = field(default_factory=asyncio.Event)
    land: asyncio.Event = field(default_factory=asyncio.Event)
    abort: asyncio.Event = field(default_factory=asyncio.Event)
    abort_reason: str = ""

    def request_abort(self, reason: str) -> None:
        if not self.abort.is_set():
            self.abort_reason = reason
        self.abort.set()


@dataclass(frozen=True)
class FlightResult:
    """How a carrier flight ended, for the CLI's summary and ``--json``."""

    outcome: str  # "landed", "aborted" (vehicle in Hold), "refused" (nothing armed), "failed"
    reason: str
    problems: tuple[str, ...] = ()
    t0_mono_s: float | None = None  # trajectory t = 0 on the link's clock
    flown_s: float = 0.0
    setpoints_sent: int = 0
    tracking_rms_m: float = math.nan  # telemetry vs. setpoint position, after the ramp
    tracking_max_m: float = math.nan
    max_speed_m_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else round(float(x), 4)
        return {"outcome": self.outcome, "reason": self.reason, "problems": list(self.problems),
                "t0_mono_s": num(self.t0_mono_s), "flown_s": num(self.flown_s),
                "setpoints_sent": self.setpoints_sent, "tracking_rms_m": num(self.tracking_rms_m),
                "tracking_max_m": num(self.tracking_max_m),
                "max_speed_m_s": num(self.max_speed_m_s)}


class _Abort(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def send_position_target(link: VehicleLink, p_enu_m: np.ndarray, v_enu_m_s: np.ndarray,
                         a_enu_m_s2: np.ndarray, yaw_enu_rad: float) -> None:
    """One SET_POSITION_TARGET_LOCAL_NED (p, v, a feed forward, yaw), ENU → NED at this edge.

    Not awaited (queued by MAVSDK), like :meth:`VehicleLink.send_attitude`.
    """
    from mavsdk.plugins.mavlink_direct import MavlinkMessage
    p, v, a = enu_to_ned(p_enu_m), enu_to_ned(v_enu_m_s), enu_to_ned(a_enu_m_s2)
    sysid = link._target_sys  # noqa: SLF001 - VehicleLink has no public position sender yet
    fields = {
        "time_boot_ms": int(link.clock() * 1000) & 0xFFFFFFFF,
        "target_system": sysid, "target_component": 1,
        "coordinate_frame": MAV_FRAME_LOCAL_NED, "type_mask": POSITION_TARGET_USE_PVA_YAW,
        "x": float(p[0]), "y": float(p[1]), "z": float(p[2]),
        "vx": float(v[0]), "vy": float(v[1]), "vz": float(v[2]),
        "afx": float(a[0]), "afy": float(a[1]), "afz": float(a[2]),
        "yaw": yaw_enu_to_ned(yaw_enu_rad), "yaw_rate": 0.0,
    }
    msg = MavlinkMessage(message_name="SET_POSITION_TARGET_LOCAL_NED", target_system_id=sysid,
                         target_component_id=1, fields_json=json.dumps(fields))
    link._direct._plugin.send_message(msg)  # noqa: SLF001 - synchronous enqueue
    link.sent_setpoints += 1


async def _vehicle_limits(link: VehicleLink, lim: CarrierLimits) -> CarrierLimits:
    """Our limits tightened to the vehicle's own (MPC_TILTMAX_AIR, MPC_XY_VEL_MAX)."""
    from dataclasses import replace

    from mavsdk.asyncio.plugins.param import ParamAsync
    param = ParamAsync(link.system)
    tilt, vmax = lim.tilt_max_deg, lim.speed_max_m_s
    with contextlib.suppress(Exception):  # a vehicle without them keeps ours
        tilt = min(tilt, await asyncio.wait_for(param.get_param_float("MPC_TILTMAX_AIR"),
                                                link.cfg.command_timeout_s))
    with contextlib.suppress(Exception):
        v = await asyncio.wait_for(param.get_param_float("MPC_XY_VEL_MAX"),
                                   link.cfg.command_timeout_s)
        if v > 0:
            vmax = min(vmax, v)
    return replace(lim, tilt_max_deg=tilt, speed_max_m_s=vmax)


class _Loop:
    """The fixed-rate setpoint loop of one flight, with its in-flight checks."""

    def __init__(self, link: VehicleLink, cfg: CarrierFlightConfig, yaw_rad: float,
                 signals: FlightSignals, on_state: Callable[[dict[str, Any]], None] | None
                 ) -> None:
        self.link, self.cfg, self.yaw = link, cfg, yaw_rad
        self.signals, self.on_state = signals, on_state
        self.period = 1.0 / cfg.setpoint_rate_hz
        self.next_t = link.clock()
        self.phase = "offboard"
        self.track_sq: list[float] = []
        self.max_speed = 0.0

    async def tick(self, p: np.ndarray, v: np.ndarray, a: np.ndarray, *, checks: bool = True,
                   measure: bool = False, extra: dict[str, Any] | None = None) -> None:
        link, cfg = self.link, self.cfg
        tel = link.telemetry
        now = link.clock()
        if checks:
            if self.signals.abort.is_set():
                raise _Abort(self.signals.abort_reason or "abort requested")
            if tel.t_position_s is None or now - tel.t_position_s > cfg.telemetry_timeout_s:
                raise _Abort(f"position telemetry older than {cfg.telemetry_timeout_s:g} s")
            x, y, z = (float(c) for c in tel.p_enu_m)
            vx, vy, vz = (float(c) for c in tel.v_enu_m_s)
            fs = fence_check(cfg.fence, x, y, z, vx, vy, vz)
            if fs.violation or fs.conflict:
                raise _Abort(f"geofence {'violation' if fs.violation else 'conflict'} at "
                             f"({x:.2f}, {y:.2f}, {z:.2f}) m (predicted stop "
                             f"{fs.predicted_inside_m:+.2f} m inside)")
            err = float(np.linalg.norm(tel.p_enu_m - p))
            if not err <= cfg.max_tracking_error_m:
                raise _Abort(f"tracking error {err:.2f} m > {cfg.max_tracking_error_m:g} m")
            if measure:
                self.track_sq.append(err * err)
            self.max_speed = max(self.max_speed, math.hypot(vx, vy, vz))
        send_position_target(link, p, v, a, self.yaw)
        if self.on_state is not None:
            state = {"phase": self.phase, "p_sp_enu_m": p.tolist(), "v_sp_enu_m_s": v.tolist(),
                     "p_enu_m": tel.p_enu_m.tolist(), "flight_mode": tel.flight_mode,
                     "armed": tel.armed, **(extra or {})}
            with contextlib.suppress(Exception):  # a broken publisher must not stop the flight
                self.on_state(state)
        self.next_t += self.period
        delay = self.next_t - link.clock()
        if delay < -self.period:  # late by a whole period: restart the schedule, no burst
            self.next_t = link.clock()
            delay = 0.0
        await asyncio.sleep(max(0.0, delay))


async def fly_carrier(link_cfg: VehicleLinkConfig, traj: CarrierConfig,
                      cfg: CarrierFlightConfig | None = None, *,
                      duration_s: float | None = None, signals: FlightSignals | None = None,
                      on_state: Callable[[dict[str, Any]], None] | None = None,
                      on_event: Callable[[str, str], None] | None = None) -> FlightResult:
    """Validate, then fly ``traj`` on the vehicle at ``link_cfg.url`` and land.

    ``duration_s`` counts from the start of the ω ramp (default: ramp + one period); the
    flight also ends when ``signals.land`` is set. Without ``signals`` the trajectory starts as
    soon as the carrier is at its start point. Never raises for a vehicle problem: the result
    says what happened (a refused trajectory arms nothing; an abort leaves the vehicle in Hold).
    """
    cfg = cfg or CarrierFlightConfig()
    if signals is None:
        signals = FlightSignals()
        signals.start.set()

    def event(kind: str, text: str) -> None:
        if on_event is not None:
            with contextlib.suppress(Exception):
                on_event(kind, text)

    problems = validate_trajectory(traj, cfg, duration_s)
    if problems:
        event("refused", "; ".join(problems))
        return FlightResult("refused", "trajectory refused before take-off", tuple(problems))
    dur = default_duration_s(traj) if duration_s is None else duration_s
    link_cfg = _with_carrier_params(link_cfg, cfg)
    try:
        async with VehicleLink(link_cfg) as link:
            return await _fly(link, traj, cfg, dur, signals, on_state, event)
    except VehicleLinkError as exc:
        event("failed", str(exc))
        return FlightResult("failed", str(exc))


def _with_carrier_params(link_cfg: VehicleLinkConfig, cfg: CarrierFlightConfig
                         ) -> VehicleLinkConfig:
    from dataclasses import replace
    # the carrier has no hover-thrust model to check against PX4's
    return replace(link_cfg, params=PX4Params(com_of_loss_t_s=cfg.of_loss_t_s,
                                              com_obl_rc_act=cfg.of_loss_action,
                                              thr_hover_tolerance=0.0))


async def _fly(link: VehicleLink, traj: CarrierConfig, cfg: CarrierFlightConfig, dur: float,
               signals: FlightSignals, on_state, event) -> FlightResult:
    await link.wait_healthy()
    await link.configure_params(hover_thrust_norm=0.5)
    lim = await _vehicle_limits(link, cfg.limits)
    from dataclasses import replace
    vcfg = replace(cfg, limits=lim)
    tel = link.telemetry
    problems = validate_trajectory(traj, vcfg, dur, takeoff_enu_m=tuple(tel.p_enu_m))
    if problems:
        event("refused", "; ".join(problems))
        return FlightResult("refused", "trajectory refused before take-off (vehicle limits "
                            f"tilt {lim.tilt_max_deg:g}°, {lim.speed_max_m_s:g} m/s)",
                            tuple(problems))
    start = start_sample(traj)
    loop = _Loop(link, cfg, traj.yaw_rad, signals, on_state)
    t0: float | None = None
    t_traj = 0.0
    zero = np.zeros(3)
    armed = False
    try:
        event("arming", "arm and take off")
        await link.arm()
        armed = True
        alt = float(start.p_enu_m[2])
        await link.takeoff(alt)
        await link.wait_until(lambda: tel.in_air and tel.p_enu_m[2] > alt - 0.25
                              and tel.flight_mode == "HOLD", cfg.takeoff_timeout_s,
                              f"take-off to {alt:g} m")
        if signals.abort.is_set():
            raise _Abort(signals.abort_reason or "abort requested")
        # offboard: PX4 wants a setpoint stream first; hold where we are
        p_hold = tel.p_enu_m.copy()
        t_end = link.clock() + cfg.prestream_s
        while link.clock() < t_end:
            await loop.tick(p_hold, zero, zero)
        await link.request_offboard()
        t_mode = link.clock()
        while tel.flight_mode != "OFFBOARD":
            if link.clock() - t_mode > link.cfg.command_timeout_s:
                raise VehicleLinkError("OFFBOARD accepted but not shown by the heartbeat "
                                       f"(mode {tel.flight_mode})")
            await loop.tick(p_hold, zero, zero)
        event("offboard", "offboard: going to the start point")
        # go to the start point, then wait there for the start signal
        loop.phase = "transit"
        t_tr = link.clock()
        while True:
            p, v, a, done = transit(p_hold, start.p_enu_m, cfg.transit_speed_m_s,
                                    link.clock() - t_tr)
            await loop.tick(p, v, a)
            if done and float(np.linalg.norm(tel.p_enu_m - start.p_enu_m)) \
                    <= cfg.start_tolerance_m:
                break
            if link.clock() - t_tr > cfg.start_timeout_s:
                raise _Abort(f"start point not reached within {cfg.start_timeout_s:g} s")
        loop.phase = "ready"
        event("ready", "at the start point, waiting for the start signal")
        while not signals.start.is_set():
            if signals.land.is_set():
                break
            await loop.tick(start.p_enu_m, zero, zero)
        # the trajectory: ramp up, cruise, ramp down on land/end
        sched = CarrierSchedule(traj, cfg.stop_ramp_s)
        t0 = link.clock()
        loop.phase = "flying"
        event("flying", f"{traj.kind}: trajectory started")
        while True:
            t_traj = link.clock() - t0
            if sched.t_stop_s is None and (signals.land.is_set() or t_traj >= dur):
                sched.stop(t_traj)
                loop.phase = "stopping"
                event("stopping", "ramping down before landing")
            if sched.stopped(t_traj):
                break
            s = sched.sample(t_traj)
            # the acceleration is fed forward ahead of time: it is what PX4's attitude loop
            # takes longest to produce (CarrierFlightConfig.accel_lead_s)
            a_ff = sched.sample(t_traj + cfg.accel_lead_s).a_enu_m_s2
            after_ramp = sched.t_stop_s is None and t_traj >= traj.ramp_s
            await loop.tick(s.p_enu_m, s.v_enu_m_s, a_ff, measure=after_ramp,
                            extra={"t_traj_s": t_traj,
                                   "omega_rad_s": sched.carrier.omega_at(t_traj)
                                   if sched.t_stop_s is None else None})
        loop.phase = "landing"
        event("landing", "trajectory done: landing")
        await link.land()
        await link.wait_until(lambda: not tel.armed or tel.landed_state == "ON_GROUND",
                              cfg.land_timeout_s, "landing")
        event("landed", "carrier landed")
        return _result(loop, "landed", "landed", t0, t_traj, link)
    except _Abort as exc:
        event("abort", exc.reason)
        if armed:
            with contextlib.suppress(Exception):
                await link.hold()
        return _result(loop, "aborted", exc.reason, t0, t_traj, link)
    except VehicleLinkError as exc:
        event("failed", str(exc))
        if armed:
            with contextlib.suppress(Exception):
                await link.hold()
        return _result(loop, "failed", str(exc), t0, t_traj, link)
    except asyncio.CancelledError:
        if armed:  # Ctrl-C / task cancelled: leave the vehicle in Hold, not in a dead stream
            with contextlib.suppress(Exception):
                await asyncio.shield(link.hold())
        raise


def _result(loop: _Loop, outcome: str, reason: str, t0: float | None, t_traj: float,
            link: VehicleLink) -> FlightResult:
    sq = loop.track_sq
    return FlightResult(outcome, reason, (), t0, t_traj if t0 is not None else 0.0,
                        link.sent_setpoints,
                        math.sqrt(sum(sq) / len(sq)) if sq else math.nan,
                        math.sqrt(max(sq)) if sq else math.nan, loop.max_speed)


# ----------------------------------------------------------------------------- ground link

async def serve_ground_commands(ground: Any, signals: FlightSignals) -> None:
    """Map operator commands from :class:`aaal_flight.ground.link.GroundLink` onto ``signals``.

    ``start_landing`` releases the carrier's trajectory (it synchronises with the follower's
    landing), ``land`` ends it, ``hold``/``abort``/``kill``/``disarm`` stop it into Hold (a
    carrier in the air is never disarmed from here: PX4's own kill switch is the way).
    """
    from aaal_flight.ground.schema import CommandKind
    async for cmd in ground.commands():
        if cmd.kind is CommandKind.START_LANDING:
            signals.start.set()
        elif cmd.kind is CommandKind.LAND:
            signals.land.set()
        else:
            signals.request_abort(f"operator {cmd.kind.value}")
