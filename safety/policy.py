"""Which trigger means what: the policy the generic :mod:`safety.engine` runs.

The table (also in docs/safety.md) maps each :class:`Reason` to a :class:`Rule`. Conflicts
and short staleness brake or hold and clear after ``clear_hold_s`` of good data; violations,
long staleness and aborts land and stay latched until disarm; kill is final. The command
shaping reasons are momentary (active on the ticks where the limiter changed the command)
and are not run through the engine: :data:`SHAPING_ACTIONS`.
"""

from __future__ import annotations

from safety.actions import Action, Reason
from safety.config import SafetyConfig
from safety.engine import Clear, Rule

SHAPING_ACTIONS: dict[Reason, Action] = {
    Reason.TILT_LIMITED: Action.LIMIT,
    Reason.THRUST_LIMITED: Action.LIMIT,
    Reason.RATE_LIMITED: Action.LIMIT,
    Reason.DESCENT_LIMITED: Action.LIMIT,
    Reason.LAND_CLEARING: Action.LAND,  # the land's own first step
}


def rules(cfg: SafetyConfig) -> dict[Reason, Rule]:
    """The rule of every engine trigger, with the delays taken from ``cfg``."""
    hold = cfg.abort.clear_hold_s

    def recoverable(action: Action, clear_after_s: float = hold) -> Rule:
        return Rule(action, Clear.WHEN_FALSE, clear_after_s=clear_after_s)

    latched = Rule(Action.LAND, Clear.ON_DISARM)
    final = Rule(Action.KILL, Clear.NEVER)
    return {
        Reason.TIME_INVALID: recoverable(Action.HOLD),
        Reason.STATE_INVALID: latched,
        # A KILL in the air needs evidence that one spoofed stream cannot give alone: the
        # vehicle's attitude by itself lands (PX4 then flies its own estimate down); with the
        # follower's mocap attitude agreeing, or the fall the tilt implies in the position
        # stream, it kills (docs/safety.md, "Attitude failure").
        Reason.ATTITUDE_FAILURE: Rule(Action.LAND, Clear.ON_DISARM,
                                      activate_after_s=cfg.abort.attitude_failure_s),
        Reason.ATTITUDE_FAILURE_CONFIRMED: Rule(Action.KILL, Clear.NEVER,
                                                activate_after_s=cfg.abort.attitude_failure_s),
        Reason.FENCE_PREDICTED: recoverable(Action.HOLD),
        Reason.FENCE_BREACH: latched,
        # Brake before the ground does it: recoverable, since the descent-rate limit keeps a
        # released command slow (no latch: the landing itself ends at a surface).
        Reason.FLOOR_PREDICTED: recoverable(Action.HOLD),
        # The logic keeps q = 1 (it stops descending) until the check passes: tell, don't stop.
        Reason.TOUCHDOWN_BLOCKED: recoverable(Action.WARN, 0.0),
        Reason.POSE_COAST: recoverable(Action.LIMIT, 0.0),
        Reason.POSE_LOST: latched,
        Reason.CAMERA_COAST: recoverable(Action.LIMIT, 0.0),
        Reason.CAMERA_LOST: latched,
        Reason.MARKER_LOST: recoverable(Action.HOLD),
        Reason.MARKER_LOST_ABORT: latched,
        Reason.TELEMETRY_LOST: latched,
        # Each vehicle-telemetry check has its own reason: the log and the operator say which.
        # Without attitude the tilt checks and the controller's yaw are blind; without a
        # heartbeat the vehicle is gone as far as the app can tell; a dead telemetry task froze
        # its part of the state: land (PX4 flies down on its own estimate).
        Reason.ATTITUDE_LOST: latched,
        Reason.HEARTBEAT_LOST: latched,
        Reason.TELEMETRY_TASK_DEAD: latched,
        # Heartbeats come but the mode does not update: the app cannot tell whether PX4 is still
        # in offboard; stop the approach until it can (nothing is wrong with the flying itself).
        Reason.FLIGHT_MODE_STALE: recoverable(Action.HOLD),
        Reason.LINK_LOST: latched,
        Reason.GROUND_LINK_LOST: recoverable(Action.WARN),
        # An operator who cannot see or stop the flight for this long: land (PX4 does the same
        # for its own data link after COM_DL_LOSS_T, 10 s by default).
        Reason.GROUND_LINK_LOST_LONG: Rule(Action.LAND, Clear.ON_DISARM,
                                           activate_after_s=cfg.watchdog.ground_link_land_s),
        # Someone else may be steering the carrier's pose: stop following it (not before q = 2
        # is committed, like the pose watchdogs).
        Reason.POSE_SUSPECT: recoverable(Action.HOLD),
        Reason.COMMAND_STALE: recoverable(Action.HOLD),
        Reason.LOOP_FROZEN: latched,
        Reason.LOOP_LATE: recoverable(Action.WARN),
        Reason.COMMAND_INVALID: recoverable(Action.HOLD),
        Reason.COMMAND_NONUNIT: recoverable(Action.WARN, 0.0),
        Reason.ESTIMATOR_NOT_CONVERGED: recoverable(Action.HOLD),
        # A battery recovers its voltage when the load drops: do not let that clear it.
        Reason.BATTERY_LOW: Rule(Action.WARN, Clear.ON_DISARM),
        Reason.BATTERY_CRITICAL: latched,
        Reason.BATTERY_UNKNOWN: recoverable(Action.WARN),
        Reason.LANDING_TIMEOUT: latched,
        Reason.OPERATOR_HOLD: Rule(Action.HOLD, Clear.ON_RESUME),
        Reason.OPERATOR_LAND: latched,
        Reason.OPERATOR_KILL: final,
        Reason.SIGNAL_ABORT: latched,
    }
