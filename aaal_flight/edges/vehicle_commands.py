"""The vehicle link's commands: PX4 parameters, arm / take-off / land / hold / disarm / kill /
flight termination, and offboard attitude + thrust (SET_ATTITUDE_TARGET, the quaternion
converted ENU/FLU → NED/FRD through ``mocap.base.frames``)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from collections.abc import Callable

import numpy as np

from aaal_flight.edges.mavsdk_io import VehicleLinkError, bounded
from mocap.base.frames import quat_enu_flu_to_ned_frd
from mocap.base.px4_modes import (
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    AutoSubMode,
    MainMode,
)
from mocap.base.tasks import reap

# SET_ATTITUDE_TARGET type_mask: ignore body roll, pitch and yaw rates
ATTITUDE_TARGET_IGNORE_RATES = 1 | 2 | 4
MAV_RESULT_ACCEPTED = 0
MAV_CMD_DO_FLIGHTTERMINATION = 185


class VehicleCommands:
    """The command half of :class:`~aaal_flight.edges.vehicle_link.VehicleLink` (a mixin: it
    uses the link's ``cfg``, ``clock``, ``system``, ``telemetry``, ``_direct``, ``_target_sys``)."""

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
        to OFFBOARD and wait until the heartbeat shows it, the stream never pausing.

        PX4 judges the stream when the DO_SET_MODE reaches it (a resend of the command, after
        a lost or slow ack, reaches it later) and needs it at once after the switch
        (COM_OF_LOSS_T): so the stream runs beside the command. A refusal (the stream was
        short of PX4's window on a starved machine: "no setpoint stream") is asked again,
        streaming on, up to ``offboard_attempts`` times, ``offboard_retry_s`` apart.
        """
        async def stream() -> None:
            while True:
                self.send_attitude(*setpoint())
                await asyncio.sleep(0.02)

        self.offboard_refusals.clear()
        streaming = asyncio.create_task(stream(), name="offboard-stream")
        try:
            t_end = self.clock() + self.cfg.offboard_prestream_s
            while self.clock() < t_end:
                await asyncio.sleep(0.02)
            for attempt in range(1, self.cfg.offboard_attempts + 1):
                try:
                    await self.request_offboard()
                    break
                except VehicleLinkError as exc:
                    if attempt == self.cfg.offboard_attempts:
                        raise
                    self.offboard_refusals.append(str(exc))
                    await asyncio.sleep(self.cfg.offboard_retry_s)
            t0 = self.clock()
            while self.telemetry.flight_mode != "OFFBOARD":
                if self.clock() - t0 > self.cfg.command_timeout_s:
                    raise VehicleLinkError("vehicle accepted OFFBOARD but its heartbeat does "
                                           f"not show it (mode {self.telemetry.flight_mode})")
                await asyncio.sleep(0.02)
        finally:
            await reap([streaming])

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
