"""The flight application: the control core flown through MAVSDK behind the safety supervisor.

Tasks, each with one owner (DESIGN.md): vehicle telemetry (``VehicleLink``), the pose source,
the control loop (``flight_loop.py`` around the closed-loop tick of ``aaal_flight.loop``), the
ground link; this module brings the flight up and shuts it down. A watchdog *thread*
(``watchdog.py``) watches the control loop's heartbeat and switches PX4 to hold if the loop
goes silent, without the loop's help; and since setpoints are sent by the loop itself (no
MAVSDK resender), a dead process leaves nothing streaming and PX4's own offboard-loss failsafe
takes over.

Every way out — landing done, supervisor abort, operator command, Ctrl-C/SIGTERM, a crashed
task — ends in a defined vehicle action (disarmed on the pad, PX4 land, or hold) and a closed
log with a summary event.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import time
from collections.abc import Awaitable, Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from aaal_flight.core.controller import Controller
from aaal_flight.core.types import FollowerState
from aaal_flight.edges.pose_sources import CameraSource, MocapSource, PoseSource, PoseSourceError
from aaal_flight.edges.state_history import StateHistory
from aaal_flight.edges.vehicle_link import VehicleLink, VehicleLinkError, bounded
from aaal_flight.follower.bringup import Bringup
from aaal_flight.follower.config import FlightConfig
from aaal_flight.follower.flight_loop import FlightLoop
from aaal_flight.follower.records import FlightResult
from aaal_flight.follower.terminal import command_terminal
from aaal_flight.follower.watchdog import LoopWatchdog
from aaal_flight.log.replay import (
    MEASUREMENT_TOPIC,
    PRESTREAM_TOPIC,
    encode_measurement,
    encode_prestream,
)
from aaal_flight.log.writer import GROUND_COMMAND_TOPIC, FlightLog, new_flight_dir
from aaal_flight.loop.build import make_controller
from aaal_flight.loop.tick import ClosedLoop, operator_of
from mocap.base.frames import quat_from_yaw, yaw_of
from mocap.base.tasks import reap
from safety.actions import Operator
from safety.preflight import PreflightInput, preflight
from safety.supervisor import Supervisor

__all__ = ["FlightAborted", "FlightApp", "FlightResult"]


class FlightAborted(RuntimeError):
    """The flight stopped before its landing sequence (a clear message); the shutdown lands
    whatever is in the air."""


_Q_UNUSED = np.array([1.0, 0.0, 0.0, 0.0])


class FlightApp:
    """One flight. ``await FlightApp(cfg).run()`` → :class:`FlightResult`."""

    def __init__(self, cfg: FlightConfig, *, clock: Callable[[], float] = time.monotonic,
                 log_dir: str | Path | None = None, label: str = "flight",
                 carrier_path_enu_m: np.ndarray | None = None,
                 operator_queue: asyncio.Queue | None = None,
                 start_gate: Callable[[], Awaitable[None]] | None = None,
                 approach_gate: Callable[[], bool] | None = None) -> None:
        self.cfg = cfg
        self.clock = clock
        self.history = StateHistory(span_s=2.0)
        self.loop = ClosedLoop(make_controller(cfg.controller), Supervisor(cfg.safety),
                               touchdown_thrust_frac=cfg.landing.touchdown_thrust_frac)
        self.link = VehicleLink(cfg.vehicle, clock=clock, on_position=self._on_position,
                                on_attitude=self.history.add_attitude)
        self.source: PoseSource = (CameraSource(cfg.camera, self.history, clock)
                                   if cfg.source == "camera"
                                   else MocapSource(cfg.mocap, self.history, clock))
        self.ground = None
        if cfg.ground.enabled:
            from aaal_flight.ground.link import GroundLink
            self.ground = GroundLink(cfg.ground, clock=clock)
        self._log_root = Path(log_dir) if log_dir is not None else Path(cfg.log.dir)
        self._label = label
        self.log: FlightLog | None = None
        self.live = None  # the live Foxglove view (log.live), started with the log
        self._live_note = ""
        self.result = FlightResult()
        self._carrier_path = carrier_path_enu_m
        self._operator_queue = operator_queue
        self._start_gate = start_gate  # awaited after take-off, before offboard (dry run)
        # polled each tick: until it says yes, the follower synchronizes (q = 0) and does not
        # descend (the dry run's camera flight tracks the carrier through its ω ramp first)
        self._approach_gate = approach_gate
        self._signal_abort = False
        self._tasks: list[asyncio.Task] = []
        self._main_task: asyncio.Task | None = None
        self._loop_running = False
        self._cancelled_by_signal = False
        self._shut_down = False
        # set when the app ended the flight in a deliberate vehicle state (disarmed on the pad,
        # PX4 land/kill asked, PX4's own failsafe or a pilot took over); otherwise the
        # shutdown asks PX4 to land whatever is still in the air
        self._final_action: str | None = None
        self._closers: list[Callable[[], object]] = []
        self.external_vision = None
        self.own_pose = None  # the follower's own mocap pose, logged (log/own_pose.py)
        self._t_landing_start: float | None = None
        self.watchdog = LoopWatchdog(cfg.landing.loop_freeze_s, self._freeze_hold,
                                     land_after_s=cfg.landing.loop_frozen_land_s,
                                     on_frozen_long=self._frozen_land)
        self.flight_loop = FlightLoop(self)

    @property
    def controller(self) -> Controller:
        return self.loop.controller

    @property
    def landing_start_s(self) -> float | None:
        """When OFFBOARD took over and the control loop began (app clock); None before."""
        return self._t_landing_start

    # -- telemetry hook (event loop) ------------------------------------------------------
    def _on_position(self, t_s: float, p_enu_m: np.ndarray, v_enu_m_s: np.ndarray) -> None:
        # the attitude of a position sample is unused: the history keeps its own (add_attitude)
        self.history.add_position(FollowerState(t_s, p_enu_m, v_enu_m_s, _Q_UNUSED))

    def _freeze_hold(self) -> None:
        """Watchdog thread: the loop is silent; ask PX4 to hold (no await, no loop needed)."""
        self.link.hold_nowait()

    def _frozen_land(self) -> None:
        """Watchdog thread: the loop stayed frozen after the hold; ask PX4 to land."""
        self.link.land_nowait()

    def _start_live(self):
        """The live Foxglove view, if configured; one that cannot start is told, not fatal."""
        live_cfg = self.cfg.log.live
        if not live_cfg.enabled:
            return None
        from aaal_flight.log.live import LiveView
        from aaal_flight.resources import MissingExtra
        try:
            live = LiveView(live_cfg)
        except (MissingExtra, RuntimeError, OSError) as exc:
            self._live_note = f"live view not started: {exc}"
            return None
        self._live_note = f"live view: ws://{live_cfg.host}:{live.port} (Foxglove)"
        return live

    def _event(self, kind: str, **fields: Any) -> None:
        t = self.clock()
        if self.log is not None:
            self.log.event(kind, t, **fields)
        if self.ground is not None:
            self.ground.publish_event(kind, str(fields.get("text", kind)), fields)

    # -- the flight -------------------------------------------------------------------------
    async def run(self) -> FlightResult:
        cfg = self.cfg
        self.live = self._start_live()
        self.log = FlightLog(new_flight_dir(self._log_root, self._label),
                             meta={"config": asdict(cfg), "t_start_s": self.clock()},
                             fsync_period_s=cfg.log.fsync_period_s, clock=self.clock,
                             camera_frame_every=cfg.log.camera_frame_every,
                             camera_format=cfg.log.camera_format, live=self.live)
        self.source.recorder = self.log  # the raw inputs, for aaal replay
        self.result.log_dir = str(self.log.dir)
        if self._live_note:
            self._event("live", text=self._live_note)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, self._on_signal, sig)
        self._main_task = asyncio.current_task()
        try:
            if self.ground is not None:
                self._tasks.append(asyncio.create_task(self.ground.run(), name="ground-link"))
            # link, external vision first, position, origin/home, parameters, pre-arm checks
            self.bringup = Bringup(self)
            await self.bringup.run()
            await self._start_source()
            self.own_pose = self.bringup.start_own_pose_log()  # logged, never flown on
            self._preflight()
            await self._arm_and_take_off()
            await self._offboard()
            self.watchdog.start()
            await self._control_loop()
        except FlightAborted as exc:
            self.result.reason = str(exc)
            self._event("aborted_before_flight", text=str(exc))
        except (VehicleLinkError, PoseSourceError) as exc:
            self.result.reason = str(exc)
            self._event("error", text=str(exc))
        except asyncio.CancelledError:
            if not self._cancelled_by_signal:
                self.result.reason = self.result.reason or "cancelled"
                raise
            # our own signal handler cancelled the flight: shut down and report, do not raise
            if self._main_task is not None:
                self._main_task.uncancel()
            self.result.reason = self.result.reason or "signal: flight stopped"
        except Exception as exc:  # noqa: BLE001 - a crash still ends in a vehicle action
            self.result.reason = f"crash: {type(exc).__name__}: {exc}"
            self._event("crash", text=self.result.reason)
        finally:
            if not self._shut_down:
                await self._shutdown()
        return self.result

    def _on_signal(self, sig: int) -> None:
        """SIGINT/SIGTERM. In the control loop the first one asks the supervisor to land and
        the flight ends through it; before the loop (connect … offboard) there is no landing
        to fly, so the flight stops at once and the shutdown lands whatever is in the air. A
        second signal stops waiting in any phase."""
        name = signal.Signals(sig).name
        if self._shut_down:  # the shutdown lands and closes the log: let it finish
            return
        first = not self._signal_abort
        self._signal_abort = True
        if first and self._loop_running:
            self._event("signal", text=f"signal {name}: land")
            return
        self._event("signal", text=f"signal {name}: stopping now")
        self._cancelled_by_signal = True
        if self._main_task is not None and not self._main_task.done():
            self._main_task.cancel()

    async def _start_source(self) -> None:
        await self.source.start()
        self._tasks.append(asyncio.create_task(self._pump_source(), name="pose-source"))

    async def _pump_source(self) -> None:
        """Feed measurements to the estimator as they arrive (not only at control ticks)."""
        while True:
            for m in self.source.drain():
                now = self.clock()
                self.loop.measure(m, t_now_s=now)
                if self.log is not None:  # what aaal replay feeds the loop, in this order
                    self.log.record(MEASUREMENT_TOPIC, now, encode_measurement(m, now),
                                    "aaal.Measurement")
            await asyncio.sleep(0.002)

    def _preflight(self) -> None:
        tel = self.link.telemetry
        now = self.clock()
        est = self.controller.estimator.estimate(now)
        path = self._carrier_path
        if path is None:
            path = (np.array([est.p_enu_m]) if est is not None
                    else np.array([tel.p_enu_m]))
        failures = preflight(self.cfg.safety, PreflightInput(
            start_enu_m=tel.p_enu_m, carrier_path_enu_m=path,
            estimator_converged=True,  # checked again before offboard (needs measurements)
            link_ok=tel.connected,
            telemetry_age_s=(now - tel.t_position_s) if tel.t_position_s is not None
            else math.inf,
            battery_frac=tel.battery_frac))
        if failures:
            raise FlightAborted("pre-flight checks failed: " + "; ".join(map(str, failures)))
        self._event("preflight", text="pre-flight checks passed")

    async def _arm_and_take_off(self) -> None:
        v = self.cfg.vehicle
        tel = self.link.telemetry
        if not tel.armed:
            if v.arm == "operator":
                self._event("wait_arm", text="waiting for the operator to arm")
                await self.link.wait_until(lambda: tel.armed, 120.0, "the operator to arm")
            else:
                await self.link.arm()
                self._event("armed", text="armed")
        if tel.p_enu_m[2] < v.takeoff_altitude_m - 0.3:
            await self.link.takeoff(v.takeoff_altitude_m)
            await self.link.wait_until(lambda: tel.p_enu_m[2] > v.takeoff_altitude_m - 0.2,
                                       30.0, f"take-off to {v.takeoff_altitude_m:g} m")
            await asyncio.sleep(1.0)  # settle in hold
            self._event("takeoff", text=f"at {tel.p_enu_m[2]:.2f} m")

    def _hover_setpoint(self) -> tuple[np.ndarray, float]:
        """The pre-stream before offboard: level hover, through the supervisor's limits (the
        first supervised tick is then rate-limited from it)."""
        t = self.clock()
        q = quat_from_yaw(yaw_of(self.link.telemetry.q_wxyz))
        thrust = self.cfg.controller.vehicle.hover_thrust_norm
        if self.log is not None:  # aaal replay primes its supervisor the same way
            self.log.record(PRESTREAM_TOPIC, t, encode_prestream(t, q, thrust), "aaal.Prestream")
        return self.loop.prestream(t, q, thrust)

    async def _offboard(self) -> None:
        if self._start_gate is not None:
            self._event("wait_gate", text="waiting for the start gate")
            await self._start_gate()
        est_deadline = self.clock() + 5.0
        while not self.controller.estimator.converged:
            if self.clock() > est_deadline:
                raise FlightAborted("the carrier estimator did not converge within 5 s "
                                    "(no or poor carrier measurements)")
            await asyncio.sleep(0.05)
        if self.cfg.landing.start == "operator":
            await self._wait_start_command()
        await self.link.start_offboard(self._hover_setpoint)
        for why in self.link.offboard_refusals:  # asked again, and taken
            self._event("offboard_retry", text=f"{why}: asked again, streaming on")
        self._t_landing_start = self.clock()
        self._event("offboard", text="offboard attitude control: landing sequence started")

    async def _wait_start_command(self) -> None:
        """Hover (PX4 holds after the take-off) until the operator's start_landing.

        Every other command is acted on here too, not dropped: the ground link has already
        acked it as accepted, so an abort the operator sent while waiting must land the
        vehicle, and a kill must kill it (found in review: this loop used to discard them).
        """
        self._event("wait_start", text="waiting for the operator's start_landing")
        while True:
            op = Operator.NONE
            start = False
            for c in self._take_commands():
                self._event("operator", text=f"operator: {c} (before the landing started)")
                start = start or c == "start_landing"
                op = max(op, operator_of([c], in_air=self.link.telemetry.in_air))
            if op is Operator.KILL:
                await self._terminal("kill")
                raise FlightAborted("operator kill before the landing started")
            if op is Operator.LAND:
                # the shutdown lands whatever is in the air and not left in a deliberate state
                raise FlightAborted("operator abort before the landing started: land")
            if start and op is not Operator.HOLD:  # a hold in the same breath keeps waiting
                return
            if self._signal_abort:
                raise FlightAborted("signal before the landing started")
            await asyncio.sleep(0.05)

    def _take_commands(self) -> list[str]:
        """Operator commands since the last call: the ground link's, then the local queue's."""
        cmds: list[str] = []
        if self.ground is not None:
            taken = self.ground.take_commands()
            if self.log is not None:
                for c in taken:  # the ground-link traffic: what the operator asked
                    self.log.record(GROUND_COMMAND_TOPIC, c.t_received_s,
                                    {"seq": c.seq, "kind": c.kind.value,
                                     "t_received_s": c.t_received_s})
            cmds += [c.kind.value for c in taken]
        if self._operator_queue is not None:
            while not self._operator_queue.empty():
                cmds.append(str(self._operator_queue.get_nowait()))
        return cmds

    async def _control_loop(self) -> None:
        self._loop_running = True
        try:
            await self.flight_loop.run()
        finally:
            self._loop_running = False

    def _left_offboard(self, t: float) -> bool:
        return self.flight_loop.left_offboard(t)

    async def _terminal(self, action: str) -> None:
        """A vehicle command that ends the flight (land, kill, disarm, hold). The loop watchdog
        stands down first: a slow acknowledgement must not look like a frozen loop and have
        the watchdog's hold override what was just asked."""
        self.watchdog.disarm()
        self._final_action = action
        done = await command_terminal(
            self.link, action, lambda kind, text: self._event(kind, text=text, action=action),
            flight_termination=self.cfg.vehicle.flight_termination)
        if done != action:
            # every try refused: None lets the shutdown land what is still in the air
            self._final_action = done

    def _check_tasks(self) -> None:
        """A task that died (pose pump, ground link, external vision) ends the flight through
        the crash path, which lands: nothing may fail silently."""
        for task in self._tasks:
            if task.done() and not task.cancelled() and task.exception() is not None:
                raise RuntimeError(f"task {task.get_name()} failed: {task.exception()!r}")

    async def _shutdown(self) -> None:
        self._shut_down = True
        with contextlib.suppress(Exception):
            self.watchdog.stop()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.remove_signal_handler(sig)
        tel = self.link.telemetry
        # Whatever is still in the air and was not left in a deliberate state lands: a
        # failure after take-off, a refused offboard, a signal before the loop, a crash.
        if tel.armed and tel.in_air and self._final_action is None:
            self._event("shutdown_land", text=f"flight ended in {tel.flight_mode} in the air: "
                        "PX4 land")
            with contextlib.suppress(Exception):
                await bounded(self.link.land(), self.cfg.vehicle.command_timeout_s)
        await reap(self._tasks)  # each really ended (one cancel can be lost on 3.11)
        with contextlib.suppress(Exception):
            await self.source.stop()
        for close in reversed(self._closers):
            with contextlib.suppress(Exception):
                close()
        if self.external_vision is not None:
            self._event("external_vision_counters", text="external vision",
                        counters=asdict(self.external_vision.counters))
        self.result.supervisor_actions = dict(self.flight_loop.action_counts)
        with contextlib.suppress(Exception):
            self.result.source_counters = self.source.status().counters()
        self.result.link_counters = self.link.counters()
        if self.own_pose is not None:
            self.own_pose.drain()
            self.result.follower_mocap = self.own_pose.counters()
        if self.watchdog.fired:
            self.result.supervisor_actions["WATCHDOG_HOLD"] = self.watchdog.fired
        if self.log is not None:
            self.result.log_failed = self.log.failed
            self.result.log_lost_rows = self.log.lost_rows
            self._event("summary", text=self.result.reason, result=self.result.as_dict())
            self.log.close()
        if self.live is not None:
            self.live.close()
        with contextlib.suppress(Exception):
            await self.link.close()

