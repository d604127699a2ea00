"""The benchmark's success definition: fixed, not a scenario parameter (docs/benchmark.md).

A landing succeeds when the hybrid logic reaches q = 2 within :data:`TIMEOUT_S` of simulated
time from the fixed start, and at that moment the true planar error between follower and pad
centre is at most :data:`PLANAR_ERROR_MAX_M` and the closing speed (follower's vertical speed
relative to the pad, downwards) is at most :data:`CLOSING_SPEED_MAX_M_S`; with no abort on the
way (floor, carrier body, geofence, non-finite command) and the true tilt never beyond the
vehicle's limit (plus :data:`TILT_MARGIN_DEG`: PX4's attitude loop follows a setpoint that moves
along the tilt limit with up to about a degree of error — the limit is the command's, as
PX4's ``MPC_TILTMAX_AIR`` is).
"""

from __future__ import annotations

from enum import Enum

TIMEOUT_S = 60.0
PLANAR_ERROR_MAX_M = 0.15  # the benchmark pad's usable radius, whatever the logic's r_m
CLOSING_SPEED_MAX_M_S = 1.0
TILT_MARGIN_DEG = 1.5
GEOFENCE_M = 15.0  # follower farther than this from the pad: the supervisor would abort


class Outcome(Enum):
    """Why a simulated landing ended; the value is the readable message."""

    LANDED = "landed: q = 2 over the pad within the limits"
    TIMEOUT = f"timeout: the logic did not reach q = 2 within {TIMEOUT_S:g} s"
    OFF_CENTER = f"q = 2 reached with the planar error above {PLANAR_ERROR_MAX_M:g} m"
    HARD = f"q = 2 reached with the closing speed above {CLOSING_SPEED_MAX_M_S:g} m/s"
    TILT = "the vehicle tilted beyond its limit"
    FLOOR = "the follower hit the floor"
    CARRIER = "the follower struck the carrier outside the pad"
    PAD_BEFORE_Q2 = "the follower touched the pad before the logic reached q = 2"
    GEOFENCE = f"safety abort: the follower left the {GEOFENCE_M:g} m fence around the pad"
    NON_FINITE = "the controller returned a non-finite command"
    SAFETY_ABORT = "safety abort: the supervisor in the loop commanded land or kill"

    @property
    def landed(self) -> bool:
        return self is Outcome.LANDED
