"""The control-loop phase of a flight: the I/O around the closed-loop tick.

At ``controller.rate_hz``: the tick's input from the vehicle telemetry, the pose source's
status and the operator's commands; the closed-loop tick (``aaal_flight.loop``, the object the
simulator calls too); what it decided sent to PX4 (a setpoint, or a terminal land/kill); one
log row and one ground telemetry sample; and the ways the phase ends (touchdown on the pad,
PX4 leaving offboard, an abort). It works on its :class:`~aaal_flight.follower.app.FlightApp`'s
parts (link, source, log, ground link, watchdog) and reports into its result.
"""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from aaal_flight.core.types import ControllerRecord, FollowerState
from aaal_flight.follower.records import (
    link_status,
    telemetry_sample,
    tick_row,
)
from aaal_flight.log.replay import TICK_INPUT_TOPIC, encode_tick
from aaal_flight.log.writer import GROUND_TELEMETRY_TOPIC
from aaal_flight.loop.messages import TickInput, TickOutput
from mocap.base.frames import tilt_rad
from safety.actions import Action
from safety.messages import SupervisorOutput

if TYPE_CHECKING:
    from aaal_flight.follower.app import FlightApp


class FlightLoop:
    """The loop of one flight's landing sequence (``await FlightLoop(app).run()``)."""

    def __init__(self, app: FlightApp) -> None:
        self.app = app
        self.action_counts: dict[str, int] = {}  # supervisor actions entered, by name
        self._last_action = Action.NONE
        self._offboard_seen = False
        self._t_not_offboard: float | None = None
        self._log_failure_told = False

    def operator_commands(self) -> tuple[str, ...]:
        """The operator's commands since the last tick (ground link, then the local queue),
        each logged as an event."""
        cmds = tuple(self.app._take_commands())
        for c in cmds:
            self.app._event("operator", text=f"operator: {c}")
        return cmds

    def tick_input(self, t: float, commands: tuple[str, ...]) -> TickInput:
        """The tick's input in flight: telemetry, the pose source's status, the links."""
        app = self.app
        tel = app.link.telemetry
        return TickInput(
            t_s=t, follower=tel.follower_state(t), source=app.source.status(),
            link=link_status(tel, app.link.telemetry_tasks_alive(),
                             True if app.ground is None else app.ground.connected),
            operator_commands=commands,
            approach_allowed=app._approach_gate is None or app._approach_gate(),
            t_landing_start_s=app._t_landing_start, signal_abort=app._signal_abort,
            own_mocap=self.own_mocap(t))

    def own_mocap(self, t: float) -> tuple[float, np.ndarray] | None:
        """The follower's own mocap attitude (capture time, q), where the flight has it: what
        an attitude-failure KILL needs besides the vehicle's telemetry (docs/safety.md)."""
        own = self.app.own_pose
        latest = None if own is None else own.sub.latest(own.body, t)
        if latest is None:
            return None
        return latest.msg.t_capture_s, np.asarray(latest.msg.q_wxyz, dtype=float)

    async def run(self) -> None:
        app, cfg, result = self.app, self.app.cfg, self.app.result
        period = 1.0 / cfg.controller.rate_hz
        t_next = app.clock()
        t_prev_tick: float | None = None
        periods: list[float] = []
        touchdown_since: float | None = None
        t_end = app.clock() + cfg.landing.max_flight_s
        while True:
            t_next += period
            delay = t_next - app.clock()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                t_next = app.clock()  # late: do not try to catch up with a burst
            t = app.clock()
            app.watchdog.beat()
            app._check_tasks()
            if t_prev_tick is not None:
                periods.append(t - t_prev_tick)
            t_prev_tick = t
            commands = self.operator_commands()
            if t > t_end:
                app._signal_abort = True  # a flight that never ends is a failure: land
                result.reason = result.reason or "max flight time"
            inp = self.tick_input(t, commands)
            res = app.loop.step(inp)
            if app.log is not None:
                app.log.record(TICK_INPUT_TOPIC, t, encode_tick(inp, res), "aaal.TickInput")
            if res.supervisor is not None:
                self._note_supervisor(res.supervisor)
            done = await self._act(res)
            if res.touchdown and touchdown_since is None:
                touchdown_since = t
                self._touchdown(res.record, inp.follower)
            if app.log is not None:
                self._log(tick_row(inp, res, app.link.telemetry))
            if app.ground is not None:
                sample = telemetry_sample(res, app.link.telemetry, cfg.controller,
                                          app.controller.estimator.converged)
                if app.ground.publish_telemetry(sample, t) and app.log is not None:
                    # the ground-link traffic: what the operator's console was sent
                    app.log.record(GROUND_TELEMETRY_TOPIC, t, sample, copy=True)
            result.ticks += 1
            result.max_tilt_deg = max(result.max_tilt_deg,
                                      math.degrees(tilt_rad(inp.follower.q_wxyz)))
            if done:
                break
            if touchdown_since is not None and self._landed_on_pad():
                await self._finish_touchdown()
                break
            if touchdown_since is not None \
                    and t - touchdown_since > cfg.landing.touchdown_timeout_s:
                app._event("touchdown_timeout", text="no touchdown seen: PX4 land")
                await app._terminal("land")
                break
            if self.left_offboard(t):
                break
        app.watchdog.disarm()
        if periods:
            result.loop_period_p99_ms = float(np.percentile(periods, 99) * 1000)

    def left_offboard(self, t: float) -> bool:
        """PX4 left OFFBOARD by itself (the watchdog's hold, COM_OF_LOSS_T, a GCS or RC switch):
        it ignores our setpoints now, so the flight ends and PX4 keeps its mode (else the loop
        would go on "landing" against a vehicle in Hold)."""
        app = self.app
        mode = app.link.telemetry.flight_mode
        if mode == "OFFBOARD":
            self._t_not_offboard = None
            self._offboard_seen = True
            return False
        if self._t_not_offboard is None:
            self._t_not_offboard = t
        if t - self._t_not_offboard < 0.1:  # one heartbeat's worth of doubt
            return False
        if not self._offboard_seen and t - self._t_not_offboard < 3.0:
            return False  # right after DO_SET_MODE: the heartbeat may not show it yet
        why = f"PX4 left offboard (mode {mode})"
        if app.watchdog.fired:  # our own hold: say so, the mode alone reads as PX4's failsafe
            why += (f" after the loop watchdog's hold (control loop silent > "
                    f"{app.cfg.landing.loop_freeze_s:g} s)")
        else:
            app._final_action = f"px4:{mode}"  # PX4's failsafe or a pilot: leave it theirs
        app.result.reason = app.result.reason or why
        keeps = "" if app.watchdog.fired else ", PX4 keeps its mode"  # else the shutdown lands
        app._event("offboard_lost", text=f"{why}: flight ended{keeps}", mode=mode)
        return True

    def _note_supervisor(self, out: SupervisorOutput) -> None:
        name = out.action.name
        if out.action != self._last_action or out.activated or out.cleared:
            self.app._event("supervisor",
                            text=f"{name}: " + ", ".join(r.message for r in out.triggers),
                            action=name, activated=[r.name for r in out.activated],
                            cleared=[r.name for r in out.cleared])
            if out.action != self._last_action:
                self.action_counts[name] = self.action_counts.get(name, 0) + 1
        self._last_action = out.action

    async def _act(self, res: TickOutput) -> bool:
        """Send what the tick decided; True when the flight is over."""
        app = self.app
        if res.setpoint is not None:
            app.link.send_attitude(res.setpoint.q_wxyz, res.setpoint.thrust_norm)
            return False
        out = res.supervisor
        assert out is not None  # only the supervisor withholds the setpoint
        if out.action == Action.KILL:
            app._event("kill", text="supervisor KILL: disarm")
            await app._terminal("kill")
            app.result.reason = app.result.reason or "kill: " + _reasons(out)
        else:
            app._event("land", text="supervisor LAND: PX4 land mode")
            await app._terminal("land")
            app.result.reason = app.result.reason or "abort: " + _reasons(out)
        return True

    def _touchdown(self, rec: ControllerRecord, follower: FollowerState) -> None:
        app, e = self.app, rec.e_p
        app.result.touchdown_error_m = float(math.hypot(e[0], e[1]))
        app.result.touchdown_vz_m_s = float(follower.v_enu_m_s[2] - rec.target.v_enu_m_s[2])
        if app._t_landing_start is not None:
            app.result.landing_time_s = rec.t_s - app._t_landing_start
        app._event("q2", text=f"q = 2: touchdown, planar error "
                   f"{app.result.touchdown_error_m:.3f} m", e_p=e)

    def _landed_on_pad(self) -> bool:
        tel = self.app.link.telemetry
        return tel.landed_state == "ON_GROUND" or not tel.in_air

    async def _finish_touchdown(self) -> None:
        app = self.app
        on_landed = app.cfg.vehicle.on_landed
        app.result.landed = True
        app.result.reason = app.result.reason or "landed"
        app._event("landed", text=f"landed on the pad; {on_landed}")
        await app._terminal(on_landed)

    def _log(self, row: dict[str, Any]) -> None:
        log, ground = self.app.log, self.app.ground
        assert log is not None
        log.tick(row)
        vc = self.app.link.vehicle_clock  # PX4's boot-time offset: the log lines up with its .ulg
        log.vehicle_clock(float(row["t_s"]), vc.offset_s, vc.resets)
        if log.failed and not self._log_failure_told:
            self._log_failure_told = True  # the operator must know the log stopped
            if ground is not None:
                ground.publish_event("log_failed", f"flight log stopped: {log.failed}")


def _reasons(out: SupervisorOutput) -> str:
    return ", ".join(r.message for r in out.triggers) or out.action.name
