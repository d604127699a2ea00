"""What goes into one closed-loop tick and what comes out of it.

Frames and units as everywhere in aaal: world ENU, body FLU, quaternions scalar-first
``(w, x, y, z)`` body → world, times in float seconds of the app's monotonic clock. Input times
are the times the data were *taken* (``None``: never); the supervisor turns them into ages.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from aaal_flight.core.types import (
    AttitudeThrustCommand,
    ControllerRecord,
    FollowerState,
    TargetMeasurement,
)
from safety.actions import Action, Operator
from safety.messages import SupervisorOutput


@dataclass(frozen=True)
class SourceStatus:
    """The pose source's watchdog inputs. Sources subclass it with their own counters."""

    t_pose_s: float | None = None  # newest carrier measurement delivered (its taking time)
    t_camera_s: float | None = None  # newest camera frame (camera sources only)
    t_marker_s: float | None = None  # newest frame in which the marker was found

    def suspect(self) -> str | None:
        """Why the pose stream looks interfered with, or None (sources that can tell say)."""
        return None

    def counters(self) -> dict[str, int]:
        """The source's counters by name (its integer and flag fields), for the summary."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {k: int(v) for k, v in values.items()
                if not k.startswith("t_") and isinstance(v, (int, bool))}


@dataclass(frozen=True)
class LinkStatus:
    """The vehicle link and the ground link at the tick (the simulator's are always good)."""

    t_telemetry_s: float | None  # newest vehicle position telemetry (the follower state's)
    armed: bool = True
    connected: bool = True  # MAVSDK's connection state to the vehicle
    ground_link_ok: bool = True
    battery_frac: float = math.nan  # remaining, 0..1; NaN: unknown
    in_air: bool = True  # PX4's landed detector; an operator disarm lands while in the air
    # the rest of the vehicle telemetry, each watched on its own (None: never received)
    t_attitude_s: float | None = None  # newest finite attitude sample
    t_heartbeat_s: float | None = None  # newest HEARTBEAT of the configured autopilot
    t_flight_mode_s: float | None = None  # newest flight-mode update
    telemetry_tasks_ok: bool = True  # every telemetry task of the vehicle link still runs

    @classmethod
    def fresh(cls, t_s: float, **changes: object) -> LinkStatus:
        """Every vehicle stream taken at ``t_s`` (the simulator's link, tests)."""
        return dataclasses.replace(cls(t_telemetry_s=t_s, t_attitude_s=t_s, t_heartbeat_s=t_s,
                                       t_flight_mode_s=t_s), **changes)


@dataclass(frozen=True)
class TickInput:
    """Everything one tick decides from."""

    t_s: float
    follower: FollowerState
    source: SourceStatus
    link: LinkStatus
    # carrier measurements delivered with this tick (the flight app feeds its own as they
    # arrive, through :meth:`ClosedLoop.measure`)
    measurements: tuple[TargetMeasurement, ...] = ()
    operator_commands: tuple[str, ...] = ()  # operator commands since the last tick, by name
    approach_allowed: bool = True  # false: the logic stays in synchronization (q = 0)
    # when the landing sequence began (the app: offboard); None: the tick decides (below)
    t_landing_start_s: float | None = None
    signal_abort: bool = False  # SIGINT/SIGTERM seen, or the flight ran out of time
    # the follower's own mocap attitude (capture time, q body FLU → world ENU), where the flight
    # has one: the second source an attitude-failure KILL needs (docs/safety.md)
    own_mocap: tuple[float, np.ndarray] | None = None


@dataclass(frozen=True)
class Setpoint:
    """What goes to the vehicle: attitude R_p (body FLU → world ENU) and normalized thrust."""

    t_s: float
    q_wxyz: np.ndarray
    thrust_norm: float


@dataclass(frozen=True)
class TickOutput:
    """The decision of one tick.

    ``setpoint`` is ``None`` when the supervisor ended the flight (LAND or KILL: the vehicle is
    told to land or disarm, no setpoint is sent). ``command`` is what the supervisor was given:
    the controller's, or the touchdown's level set-down at q = 2.
    """

    setpoint: Setpoint | None
    command: AttitudeThrustCommand
    record: ControllerRecord
    supervisor: SupervisorOutput | None  # None: the supervisor is not engaged yet
    operator: Operator
    touchdown: bool  # q = 2 this tick

    @property
    def action(self) -> Action:
        return Action.NONE if self.supervisor is None else self.supervisor.action
