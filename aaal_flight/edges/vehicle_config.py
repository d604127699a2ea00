"""The vehicle link's configuration: the connection URL, timeouts, the PX4 parameters the flight
relies on, and the MAVLink ids of the one autopilot the link accepts."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from mocap.base.tomlconf import bounds, positive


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

