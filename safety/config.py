"""Supervisor configuration: one frozen dataclass per section, units in the names.

Bounds are in the field metadata with the same keys as ``mocap.base.tomlconf.bounds()`` (this
package may not import ``mocap``), so ``mocap.base.tomlconf.build(SafetyConfig, table)`` loads a
``[safety]`` TOML table and refuses unknown keys and out-of-range values. Cross-field
contradictions (an abort age shorter than its coast age, T_min above T_max, ...) are refused
in ``__post_init__``; checks that need the flight (fence vs. start, thrust headroom vs. the
vehicle's hover thrust) are in :mod:`safety.preflight`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal


def _b(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
       hi_open: bool = False) -> dict[str, Any]:
    # Same keys as mocap.base.tomlconf.bounds(); duplicated because safety/ imports nothing of ours.
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open}


def _pos(hi: float | None = None) -> dict[str, Any]:
    return _b(0.0, hi, lo_open=True)


def _refuse(problems: list[str], section: str) -> None:
    if problems:
        raise ValueError(f"{section}: " + "; ".join(problems))


@dataclass(frozen=True)
class FenceConfig:
    """Arena geofence (world ENU): a box or a vertical cylinder, with floor and ceiling.

    ``margin_m`` is the inner margin: a *predicted* position (p + v·lookahead + braking
    distance v²/(2·a_brake)) inside the margin band is a conflict (HOLD, brake); the position
    itself outside the fence is a violation (LAND, latched until disarm).
    """

    shape: Literal["box", "cylinder"] = "box"
    x_min_m: float = field(default=-3.0, metadata=_b(-1e4, 1e4))
    x_max_m: float = field(default=3.0, metadata=_b(-1e4, 1e4))
    y_min_m: float = field(default=-3.0, metadata=_b(-1e4, 1e4))
    y_max_m: float = field(default=3.0, metadata=_b(-1e4, 1e4))
    center_x_m: float = field(default=0.0, metadata=_b(-1e4, 1e4))
    center_y_m: float = field(default=0.0, metadata=_b(-1e4, 1e4))
    radius_m: float = field(default=3.0, metadata=_pos(1e4))
    floor_m: float = field(default=-0.5, metadata=_b(-1e3, 1e3))
    ceiling_m: float = field(default=4.0, metadata=_b(-1e3, 1e4))
    margin_m: float = field(default=0.3, metadata=_b(0.0, 100.0))
    lookahead_s: float = field(default=0.3, metadata=_b(0.0, 10.0))
    brake_accel_m_s2: float = field(default=2.5, metadata=_pos(50.0))

    def __post_init__(self) -> None:
        p = []
        if self.shape == "box":
            if not self.x_max_m - self.x_min_m > 2 * self.margin_m:
                p.append(f"x_max_m - x_min_m ({self.x_max_m - self.x_min_m:g} m) must exceed "
                         f"2·margin_m ({2 * self.margin_m:g} m)")
            if not self.y_max_m - self.y_min_m > 2 * self.margin_m:
                p.append(f"y_max_m - y_min_m ({self.y_max_m - self.y_min_m:g} m) must exceed "
                         f"2·margin_m ({2 * self.margin_m:g} m)")
        elif not self.radius_m > self.margin_m:
            p.append(f"radius_m ({self.radius_m:g}) must exceed margin_m ({self.margin_m:g})")
        if not self.ceiling_m - self.floor_m > 2 * self.margin_m:
            p.append(f"ceiling_m - floor_m ({self.ceiling_m - self.floor_m:g} m) must exceed "
                     f"2·margin_m ({2 * self.margin_m:g} m)")
        _refuse(p, "fence")


@dataclass(frozen=True)
class LimitsConfig:
    """Limits on the emitted attitude/thrust command (the tilt and yaw of the planned R_p)."""

    tilt_max_deg: float = field(default=35.0, metadata=_b(1.0, 80.0))
    coast_tilt_max_deg: float = field(default=20.0, metadata=_b(1.0, 80.0))
    thrust_min_norm: float = field(default=0.08, metadata=_b(0.0, 1.0))
    thrust_max_norm: float = field(default=0.9, metadata=_b(0.0, 1.0))
    hover_thrust_norm: float = field(default=0.5, metadata=_b(0.0, 1.0, lo_open=True))
    tilt_rate_max_deg_s: float = field(default=360.0, metadata=_pos(1e4))
    yaw_rate_max_deg_s: float = field(default=90.0, metadata=_pos(1e4))
    thrust_rate_max_per_s: float = field(default=4.0, metadata=_pos(1e3))
    quat_norm_tol: float = field(default=1e-3, metadata=_pos(0.5))

    def __post_init__(self) -> None:
        p = []
        if not self.thrust_min_norm < self.hover_thrust_norm < self.thrust_max_norm:
            p.append(f"need thrust_min_norm ({self.thrust_min_norm:g}) < hover_thrust_norm "
                     f"({self.hover_thrust_norm:g}) < thrust_max_norm "
                     f"({self.thrust_max_norm:g})")
        if self.coast_tilt_max_deg > self.tilt_max_deg:
            p.append(f"coast_tilt_max_deg ({self.coast_tilt_max_deg:g}) must not exceed "
                     f"tilt_max_deg ({self.tilt_max_deg:g})")
        _refuse(p, "limits")


@dataclass(frozen=True)
class WatchdogConfig:
    """Ages of the inputs: coast for a short age, abort past a longer one."""

    pose_coast_s: float = field(default=0.1, metadata=_pos(60.0))
    pose_abort_s: float = field(default=0.5, metadata=_pos(60.0))
    camera_required: bool = False
    camera_coast_s: float = field(default=0.15, metadata=_pos(60.0))
    camera_abort_s: float = field(default=0.6, metadata=_pos(60.0))
    marker_required: bool = False
    marker_lost_s: float = field(default=0.3, metadata=_pos(60.0))
    marker_abort_s: float = field(default=2.0, metadata=_pos(60.0))
    telemetry_lost_s: float = field(default=0.5, metadata=_pos(60.0))
    command_stale_s: float = field(default=0.1, metadata=_pos(60.0))
    command_frozen_s: float = field(default=0.3, metadata=_pos(60.0))
    deadline_s: float = field(default=0.03, metadata=_pos(10.0))
    deadline_misses: int = field(default=5, metadata=_b(1, 10_000))
    future_tolerance_s: float = field(default=0.05, metadata=_b(0.0, 10.0))
    # ground link lost this long: LAND (GROUND_LINK_LOST_LONG). Longer than a landing takes
    # (10-20 s in the dry run), so a broker blip never aborts one under way.
    ground_link_land_s: float = field(default=30.0, metadata=_b(1.0, 3600.0))
    # PX4 heartbeats at 1 Hz: three missed ones are HEARTBEAT_LOST; the flight mode (which
    # MAVSDK updates from each heartbeat) not updated for as long is FLIGHT_MODE_STALE
    heartbeat_lost_s: float = field(default=3.0, metadata=_b(0.5, 60.0))

    def __post_init__(self) -> None:
        p = []
        for coast, abort in (("pose_coast_s", "pose_abort_s"),
                             ("camera_coast_s", "camera_abort_s"),
                             ("marker_lost_s", "marker_abort_s"),
                             ("command_stale_s", "command_frozen_s")):
            if not getattr(self, coast) < getattr(self, abort):
                p.append(f"{coast} ({getattr(self, coast):g} s) must be shorter than {abort} "
                         f"({getattr(self, abort):g} s)")
        _refuse(p, "watchdog")


@dataclass(frozen=True)
class AbortConfig:
    """Abort sources other than the watchdogs, and the clear hysteresis."""

    landing_timeout_s: float = field(default=120.0, metadata=_pos(1e5))
    clear_hold_s: float = field(default=0.5, metadata=_b(0.0, 60.0))
    attitude_failure_deg: float = field(default=70.0, metadata=_b(10.0, 180.0))
    attitude_failure_s: float = field(default=0.3, metadata=_b(0.0, 10.0))
    # Corroboration of an attitude failure from the position stream: a tilt beyond the failure
    # angle cannot hold height (at 70° and hover thrust the vehicle falls at ~6.5 m/s²), so a
    # real one shows as a descent faster than this within a few tenths of a second; a spoofed
    # attitude stream on a hovering vehicle does not. Above every commanded descent rate.
    attitude_failure_fall_m_s: float = field(default=1.0, metadata=_b(0.1, 20.0))
    # the follower's own mocap attitude corroborates only while younger than this
    attitude_mocap_max_age_s: float = field(default=0.2, metadata=_b(0.0, 10.0))
    battery_warn_frac: float = field(default=0.3, metadata=_b(0.0, 1.0))
    battery_land_frac: float = field(default=0.15, metadata=_b(0.0, 1.0))

    def __post_init__(self) -> None:
        p = []
        if self.battery_land_frac > self.battery_warn_frac:
            p.append(f"battery_land_frac ({self.battery_land_frac:g}) must not exceed "
                     f"battery_warn_frac ({self.battery_warn_frac:g})")
        _refuse(p, "abort")


@dataclass(frozen=True)
class FallbackConfig:
    """The brake/hold and land commands the supervisor emits in place of the controller's."""

    hold_k_v_per_s: float = field(default=1.5, metadata=_pos(50.0))
    hold_tilt_max_deg: float = field(default=20.0, metadata=_b(1.0, 80.0))
    land_descent_m_s: float = field(default=0.5, metadata=_pos(5.0))


@dataclass(frozen=True)
class FloorConfig:
    """The vehicle near the ground (:mod:`safety.floor`): the surfaces, the contact speed the
    vehicle survives, its braking capability, the descent-rate limit by height and the check
    before the blind touchdown (q = 2). Heights are above the surface under the follower: the
    pad when over it, else the floor."""

    floor_z_m: float = field(default=0.0, metadata=_b(-1e3, 1e3))  # arena floor, world ENU z
    # the carrier's top around the pad's estimate: a follower within it comes down on the
    # carrier (the stub's top_radius_m; touching it outside the pad is a crash there too)
    carrier_radius_m: float = field(default=0.6, metadata=_pos(10.0))
    # closing speed at contact that is safe (the stub's crash is at 1.5 m/s; PX4's own
    # MPC_LAND_SPEED is 0.7 m/s)
    contact_speed_max_m_s: float = field(default=1.0, metadata=_pos(5.0))
    # upward deceleration the brake is counted on (within the hold's ±g/2 and the thrust
    # headroom, checked below) and the reaction time before it acts
    brake_accel_m_s2: float = field(default=3.0, metadata=_pos(4.905))
    lookahead_s: float = field(default=0.3, metadata=_b(0.0, 5.0))
    # the descent-rate limit: contact_speed_max_m_s at the surface, descent_max_m_s from
    # descent_slow_height_m up
    descent_max_m_s: float = field(default=2.0, metadata=_pos(20.0))
    descent_slow_height_m: float = field(default=1.5, metadata=_pos(100.0))
    # the blind touchdown starts only this close to the pad
    touchdown_height_max_m: float = field(default=0.25, metadata=_pos(5.0))
    # half the stub's pad radius: the follower drifts over a moving pad during the set-down
    # (the simulator's landing criterion is the same 0.15 m)
    touchdown_offset_max_m: float = field(default=0.15, metadata=_pos(5.0))
    touchdown_closing_max_m_s: float = field(default=0.6, metadata=_pos(5.0))
    # before PX4's vertical land: clear of the carrier's top by this much (the follower's own
    # half-span, ~0.2 m for a small quad, and a margin), moving away from the pad at
    # clear_speed_m_s relative to it, for at most clear_max_s (then PX4 lands where it is)
    land_clearance_m: float = field(default=0.3, metadata=_b(0.0, 10.0))
    clear_speed_m_s: float = field(default=0.5, metadata=_pos(5.0))
    clear_max_s: float = field(default=5.0, metadata=_b(0.0, 60.0))

    def __post_init__(self) -> None:
        p = []
        if self.descent_max_m_s < self.contact_speed_max_m_s:
            p.append(f"descent_max_m_s ({self.descent_max_m_s:g}) must not be below "
                     f"contact_speed_max_m_s ({self.contact_speed_max_m_s:g})")
        _refuse(p, "floor")


@dataclass(frozen=True)
class PreflightConfig:
    """Thresholds of the pre-flight checks."""

    battery_min_frac: float = field(default=0.6, metadata=_b(0.0, 1.0))
    telemetry_max_age_s: float = field(default=0.5, metadata=_pos(60.0))


@dataclass(frozen=True)
class SafetyConfig:
    """The ``[safety]`` table."""

    fence: FenceConfig = field(default_factory=FenceConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    abort: AbortConfig = field(default_factory=AbortConfig)
    fallback: FallbackConfig = field(default_factory=FallbackConfig)
    floor: FloorConfig = field(default_factory=FloorConfig)
    preflight: PreflightConfig = field(default_factory=PreflightConfig)

    def __post_init__(self) -> None:
        p = []
        if self.fallback.hold_tilt_max_deg > self.limits.tilt_max_deg:
            p.append(f"fallback.hold_tilt_max_deg ({self.fallback.hold_tilt_max_deg:g}) must "
                     f"not exceed limits.tilt_max_deg ({self.limits.tilt_max_deg:g})")
        # The fence's braking distance assumes a deceleration the hold law can reach.
        reach = 9.81 * math.tan(math.radians(self.fallback.hold_tilt_max_deg))
        if self.fence.brake_accel_m_s2 > reach:
            p.append(f"fence.brake_accel_m_s2 ({self.fence.brake_accel_m_s2:g}) exceeds what "
                     f"fallback.hold_tilt_max_deg allows (g·tan = {reach:.3g} m/s²)")
        # The floor's braking assumes an upward deceleration the thrust can give when level.
        up = 9.81 * (self.limits.thrust_max_norm / self.limits.hover_thrust_norm - 1.0)
        if self.floor.brake_accel_m_s2 > up:
            p.append(f"floor.brake_accel_m_s2 ({self.floor.brake_accel_m_s2:g}) exceeds what "
                     f"limits.thrust_max_norm allows (g·(T_max/T_hover − 1) = {up:.3g} m/s²)")
        _refuse(p, "safety")
