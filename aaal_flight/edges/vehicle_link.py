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

The parts live apart: ``vehicle_config`` (the config), ``mavsdk_io`` (MAVSDK plumbing and the
error type), ``vehicle_telemetry`` (what PX4 reports) and ``vehicle_commands`` (what the app
asks of it); their public names are importable from here.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

from aaal_flight.edges.mavlink_gate import PeerGate
from aaal_flight.edges.mavsdk_io import (
    VehicleLinkError,
    bounded,
    route_mavsdk_logs,
    set_gps_global_origin,
)
from aaal_flight.edges.vehicle_clock import VehicleClock
from aaal_flight.edges.vehicle_commands import (
    ATTITUDE_TARGET_IGNORE_RATES,
    MAV_CMD_DO_FLIGHTTERMINATION,
    MAV_RESULT_ACCEPTED,
    VehicleCommands,
)
from aaal_flight.edges.vehicle_config import PX4Params, VehicleLinkConfig, split_url
from aaal_flight.edges.vehicle_telemetry import Telemetry, TelemetryStreams
from mocap.base.tasks import reap

__all__ = ["ATTITUDE_TARGET_IGNORE_RATES", "MAV_CMD_DO_FLIGHTTERMINATION", "MAV_RESULT_ACCEPTED",
           "PX4Params", "Telemetry", "VehicleLink", "VehicleLinkConfig", "VehicleLinkError",
           "bounded", "route_mavsdk_logs", "set_gps_global_origin"]


class VehicleLink(TelemetryStreams, VehicleCommands):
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
        self.offboard_refusals: list[str] = []  # OFFBOARD requests refused, then asked again
        self.gate: PeerGate | None = None  # with vehicle.peer; its counters (refused …)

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
            await self._mavsdk.add_any_connection(self._mavsdk_url())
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

    def counters(self) -> dict[str, int]:
        """What the link refused (and the gate passed on), for the flight's summary."""
        out = {"telemetry_foreign": self.telemetry_foreign,
               "telemetry_malformed": self.telemetry_malformed}
        if self.gate is not None:
            out.update(peer_accepted=self.gate.accepted, peer_refused=self.gate.refused)
        return out

    def _mavsdk_url(self) -> str:
        """The URL MAVSDK connects with: the configured one, or with ``vehicle.peer`` set the
        gate's loopback TCP port (the gate listens on the configured UDP address and passes
        on the peer's datagrams only: MAVSDK cannot filter by sender)."""
        if not self.cfg.peer:
            return self.cfg.url
        _, host, port = split_url(self.cfg.url)
        assert port is not None  # VehicleLinkConfig checked it
        self.gate = PeerGate((host, port), self.cfg.peer, self.cfg.system_id,
                             self.cfg.component_id)
        return self.gate.start()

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
        await reap(self._tasks)  # each really ended (one cancel can be lost on 3.11)
        self._tasks.clear()
        if self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.destroy()  # synchronous in the native binding
            self._mavsdk = None
        if self.gate is not None:
            self.gate.close()  # kept: its counters stay readable
