"""What the supervisor can do (:class:`Action`) and why (:class:`Reason`).

Actions are ordered by severity, as in PX4's failsafe framework: the most severe active one
wins, and an :class:`~enum.IntEnum` gives the order for free. Reasons carry a readable
message (RotorPy's exit-reason habit); messages name no thresholds, so a threshold cannot
drift from its text: the numbers are in the record the supervisor returns.
"""

from __future__ import annotations

import enum


class Action(enum.IntEnum):
    """Supervisor actions, least to most severe."""

    NONE = 0  # pass the (limited) command
    WARN = 1  # pass it, tell the operator and the log
    LIMIT = 2  # a limit shaped the command, or limits are tightened (coasting)
    HOLD = 3  # brake to a hover, stop the landing
    LAND = 4  # abort: descend and land (ask PX4 to land); latched until disarm
    KILL = 5  # disarm / flight termination: final


class Reason(enum.Enum):
    """Triggers of the supervisor; the value is the message for the operator and the log."""

    # time and state
    TIME_INVALID = "supervisor time is not finite or went backwards"
    STATE_INVALID = "follower state (position, velocity or attitude) is not finite"
    ATTITUDE_FAILURE = ("vehicle-reported tilt beyond the failure angle: land (one stream, "
                        "possibly spoofed, cannot stop the motors by itself)")
    ATTITUDE_FAILURE_CONFIRMED = ("tilt beyond the failure angle, corroborated (the follower's "
                                  "mocap attitude, or a fall in the position stream): kill")
    # geofence: conflict (predicted) vs. violation (actual), as in ICAROUS
    FENCE_PREDICTED = "predicted position (with braking distance) leaves the fence margin"
    FENCE_BREACH = "follower is outside the geofence"
    # the vehicle near the ground (safety/floor.py)
    FLOOR_PREDICTED = "predicted contact with the floor or pad faster than the vehicle survives"
    TOUCHDOWN_BLOCKED = "blind touchdown not started: not close enough over the pad (q = 1 kept)"
    # watchdogs
    POSE_COAST = "pose measurements are late: coasting on the estimator"
    POSE_LOST = "pose measurements lost"
    CAMERA_COAST = "camera frames are late: coasting on the estimator"
    CAMERA_LOST = "camera frames lost"
    MARKER_LOST = "landing marker not seen"
    MARKER_LOST_ABORT = "landing marker not seen for too long"
    TELEMETRY_LOST = "vehicle position telemetry lost"
    ATTITUDE_LOST = "vehicle attitude telemetry silent or not finite"
    HEARTBEAT_LOST = "no heartbeat from the autopilot"
    FLIGHT_MODE_STALE = "PX4's flight mode not updated: what PX4 is doing is unknown"
    TELEMETRY_TASK_DEAD = "a vehicle telemetry task ended: part of the telemetry is frozen"
    LINK_LOST = "MAVLink link to the vehicle lost (MAVSDK's connection state)"
    GROUND_LINK_LOST = "ground link lost"
    GROUND_LINK_LOST_LONG = "ground link lost for too long: land"
    POSE_SUSPECT = "pose stream interfered with (second publisher, copied id or jumps): hold"
    COMMAND_STALE = "controller command is late"
    LOOP_FROZEN = "control loop frozen: no fresh command"
    LOOP_LATE = "control loop keeps missing its deadline"
    # command validity
    COMMAND_INVALID = "controller command is not finite or has a zero quaternion"
    COMMAND_NONUNIT = "controller quaternion was not unit: normalized"
    # estimator, battery, landing logic
    ESTIMATOR_NOT_CONVERGED = "target estimator has not converged"
    BATTERY_LOW = "battery low"
    BATTERY_CRITICAL = "battery critical"
    BATTERY_UNKNOWN = "battery state unknown (not finite): the battery triggers cannot fire"
    LANDING_TIMEOUT = "no touchdown within the landing time"
    # operator and signals
    OPERATOR_HOLD = "operator asked to hold"
    OPERATOR_LAND = "operator aborted: land"
    OPERATOR_KILL = "operator kill"
    SIGNAL_ABORT = "process signal (SIGINT/SIGTERM): land"
    # command shaping (momentary: active on the ticks where the limiter changed the command)
    TILT_LIMITED = "commanded tilt limited"
    THRUST_LIMITED = "commanded thrust limited"
    RATE_LIMITED = "commanded attitude, yaw or thrust rate limited"
    DESCENT_LIMITED = "descent too fast for the height: thrust raised"
    LAND_CLEARING = "land: first clear of the carrier (PX4 lands straight down)"

    @property
    def message(self) -> str:
        return self.value


class Operator(enum.IntEnum):
    """Operator command of this tick (terminal key or ground-link command); an event.

    Ordered by severity like :class:`Action`: of several commands in one tick the most severe
    wins (``max``), so a resume never undoes a hold sent with it.
    """

    NONE = 0
    RESUME = 1  # clears an operator hold (and nothing else)
    HOLD = 2
    LAND = 3
    KILL = 4
