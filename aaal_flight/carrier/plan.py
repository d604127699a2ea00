"""What a carrier flight may be asked to fly: its config and every reason to refuse a plan
before take-off (pure).

:func:`validate_trajectory` refuses a radius ≤ 0, ω beyond the tilt-limited
``ω_max = √(g·tan θ_max / R)`` (a circle of radius R at rate ω needs the centripetal
acceleration ω²R = g·tan θ), a speed beyond the vehicle's limit, a point of the whole plan
(ramp up, cruise, ramp down) outside the geofence by its margin or outside the altitude bounds,
and a point whose predicted stop (the in-flight fence check: lookahead, then braking) leaves
the margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aaal_flight.carrier.trajectory import PERIODIC_KINDS, default_duration_s, path_samples
from mocap.base.tomlconf import bounds, positive
from mocap.scene.trajectory import CarrierConfig, CarrierSample, omega_max_rad_s
from safety.config import FenceConfig
from safety.geofence import check as fence_check
from safety.geofence import inside_m

G_M_S2 = 9.80665


@dataclass(frozen=True)
class CarrierLimits:
    """What the carrier may be asked to do (checked before take-off)."""

    tilt_max_deg: float = field(default=30.0, metadata=bounds(1.0, 70.0))
    speed_max_m_s: float = field(default=3.0, metadata=positive())
    altitude_min_m: float = field(default=0.5, metadata=bounds(0.0, 100.0))
    altitude_max_m: float = field(default=3.5, metadata=bounds(0.1, 1000.0))


@dataclass(frozen=True)
class CarrierFlightConfig:
    """The carrier flight: rates, tolerances, timeouts, limits, and the arena fence."""

    setpoint_rate_hz: float = field(default=50.0, metadata=bounds(5.0, 250.0))
    transit_speed_m_s: float = field(default=0.5, metadata=bounds(0.05, 5.0))
    start_tolerance_m: float = field(default=0.15, metadata=positive())
    start_timeout_s: float = field(default=20.0, metadata=positive())
    takeoff_timeout_s: float = field(default=20.0, metadata=positive())
    land_timeout_s: float = field(default=30.0, metadata=positive())
    # ω falls linearly to 0 over this time before landing (a line brakes at its brake_m_s2)
    stop_ramp_s: float = field(default=3.0, metadata=bounds(0.0, 600.0))
    # in flight: a position this far from the setpoint, or telemetry this old, aborts (hold)
    max_tracking_error_m: float = field(default=1.0, metadata=positive())
    telemetry_timeout_s: float = field(default=0.5, metadata=positive())
    prestream_s: float = field(default=1.3, metadata=bounds(1.1, 5.0))  # PX4: > 1 s
    # PX4 offboard-loss failsafe for the carrier: 5 = Hold (the abort action too)
    of_loss_t_s: float = field(default=0.5, metadata=bounds(0.1, 5.0))
    of_loss_action: int = field(default=5, metadata=bounds(0, 7))
    check_dt_s: float = field(default=0.02, metadata=bounds(0.001, 1.0))
    # the acceleration setpoint is the plan's this much later: PX4 turns an acceleration
    # setpoint into one flown only through its attitude loop (≈ 1/MC_ROLL_P = 0.15 s at the
    # defaults, with motor lag), and on a circle a lagging acceleration has a component along
    # the velocity: the carrier speeds up and spirals out (on the stub's PX4 plant at
    # R = 1 m, 2 rad/s: r 1.31 m at 2.60 m/s without a lead, 1.01–1.02 m at 2.02 m/s with
    # 0.12 s, 0.81 m with 0.2 s; docs/design-notes.md "The carrier's circle at 2 rad/s")
    accel_lead_s: float = field(default=0.12, metadata=bounds(0.0, 0.5))
    limits: CarrierLimits = field(default_factory=CarrierLimits)
    fence: FenceConfig = field(default_factory=FenceConfig)



def tilt_needed_rad(a_enu_m_s2: np.ndarray) -> float:
    """Tilt of the thrust that produces acceleration ``a`` (thrust ∥ a + g e3)."""
    a = np.asarray(a_enu_m_s2, float)
    return math.atan2(math.hypot(a[0], a[1]), G_M_S2 + a[2])


def validate_trajectory(traj: CarrierConfig, cfg: CarrierFlightConfig,
                        duration_s: float | None = None,
                        takeoff_enu_m: tuple[float, float, float] | None = None) -> list[str]:
    """Every problem that forbids flying ``traj``; empty when it may fly.

    Checks the parameters (radius > 0, ω ≥ 0, ω below ω_max of a circle), then samples the
    whole plan — ramp up, cruise to ``duration_s`` (default: ramp + one period), ramp down —
    for speed, tilt needed, altitude bounds and the fence with its margin. ``takeoff_enu_m``
    (the vehicle's position on the ground) adds the climb above it to the fence check.
    """
    lim, fence = cfg.limits, cfg.fence
    problems: list[str] = []
    kind = traj.kind
    if kind not in (*PERIODIC_KINDS, "line", "hover"):
        return [f"unknown trajectory kind {kind!r} (expected circle, figure_eight, line, "
                "hover or vertical)"]
    numbers = [*traj.center_enu_m, traj.radius_m, traj.omega_rad_s, traj.ramp_s,
               traj.amplitude_m, traj.speed_m_s, traj.length_m, traj.accel_m_s2,
               traj.brake_m_s2]
    if not all(math.isfinite(float(x)) for x in numbers):
        return ["trajectory has a non-finite number"]
    if kind in ("circle", "figure_eight") and not traj.radius_m > 0:
        problems.append(f"radius must be > 0 m, got {traj.radius_m:g} m")
    if kind == "vertical" and not traj.amplitude_m > 0:
        problems.append(f"amplitude must be > 0 m, got {traj.amplitude_m:g} m")
    if kind in PERIODIC_KINDS and not traj.omega_rad_s >= 0:
        problems.append(f"ω must be ≥ 0 rad/s, got {traj.omega_rad_s:g} rad/s")
    if kind in PERIODIC_KINDS and not traj.ramp_s >= 0:
        problems.append(f"ramp must be ≥ 0 s, got {traj.ramp_s:g} s")
    if kind == "line":
        for name in ("speed_m_s", "length_m", "accel_m_s2", "brake_m_s2"):
            if not getattr(traj, name) > 0:
                problems.append(f"line {name} must be > 0, got {getattr(traj, name):g}")
    if not lim.altitude_min_m < lim.altitude_max_m:
        problems.append(f"altitude_min_m ({lim.altitude_min_m:g}) must be below "
                        f"altitude_max_m ({lim.altitude_max_m:g})")
    if problems:
        return problems  # the path cannot be sampled meaningfully
    if kind == "circle" and traj.radius_m > 0:
        w_max = omega_max_rad_s(traj.radius_m, lim.tilt_max_deg, G_M_S2)
        if traj.omega_rad_s > w_max:
            problems.append(
                f"ω = {traj.omega_rad_s:g} rad/s exceeds the tilt-limited ω_max = "
                f"√(g·tan {lim.tilt_max_deg:g}° / {traj.radius_m:g} m) = {w_max:.3f} rad/s")
        v = traj.omega_rad_s * traj.radius_m
        if v > lim.speed_max_m_s:
            problems.append(f"speed ω·R = {v:.3g} m/s exceeds the vehicle's "
                            f"{lim.speed_max_m_s:g} m/s")
    dur = default_duration_s(traj) if duration_s is None else duration_s
    samples = path_samples(traj, dur, cfg.check_dt_s, cfg.stop_ramp_s)
    problems += _path_problems(samples, cfg, skip_circle_limits=kind == "circle")
    if takeoff_enu_m is not None:
        x, y, z = (float(c) for c in takeoff_enu_m)
        top = samples[0].p_enu_m[2]
        for zz in (z, top):
            if inside_m(fence, x, y, max(zz, fence.floor_m + fence.margin_m)) \
                    < fence.margin_m:
                problems.append(f"the take-off column above ({x:.2f}, {y:.2f}) m is outside "
                                f"the fence by its margin {fence.margin_m:g} m")
                break
    return problems


def _path_problems(samples: list[CarrierSample], cfg: CarrierFlightConfig,
                   skip_circle_limits: bool) -> list[str]:
    """The first sample that breaks each rule (one message per rule)."""
    lim, fence = cfg.limits, cfg.fence
    found: dict[str, str] = {}
    tilt_max = math.radians(lim.tilt_max_deg)
    for s in samples:
        x, y, z = (float(c) for c in s.p_enu_m)
        where = f"at t = {s.t_s:.2f} s, p = ({x:.2f}, {y:.2f}, {z:.2f}) m"
        d = inside_m(fence, x, y, z)
        if "fence" not in found and not d >= fence.margin_m:
            found["fence"] = (f"path leaves the fence (with its {fence.margin_m:g} m margin) "
                              f"{where}: {d:+.2f} m inside")
        # the check the flight itself runs at every tick (flight._Loop.tick): a plan whose
        # stop point leaves the margin would abort in flight (the carrier holds, the pad
        # slows under a landing follower), so it is refused here, before take-off
        vx, vy, vz = (float(c) for c in s.v_enu_m_s)
        fs = fence_check(fence, x, y, z, vx, vy, vz)
        if "stop" not in found and fs.conflict:
            found["stop"] = (f"path's predicted stop (lookahead {fence.lookahead_s:g} s, "
                             f"braking at {fence.brake_accel_m_s2:g} m/s²) leaves the fence "
                             f"(with its {fence.margin_m:g} m margin) {where}: "
                             f"{fs.predicted_inside_m:+.2f} m inside; the flight would abort "
                             "there (a larger fence, a smaller ω·R or the circle moved inward)")
        if "alt" not in found and not lim.altitude_min_m <= z <= lim.altitude_max_m:
            found["alt"] = (f"altitude {z:.2f} m outside [{lim.altitude_min_m:g}, "
                            f"{lim.altitude_max_m:g}] m {where}")
        if skip_circle_limits:
            continue
        speed = float(np.linalg.norm(s.v_enu_m_s))
        if "speed" not in found and speed > lim.speed_max_m_s:
            found["speed"] = (f"speed {speed:.2f} m/s exceeds the vehicle's "
                              f"{lim.speed_max_m_s:g} m/s {where}")
        tilt = tilt_needed_rad(s.a_enu_m_s2)
        if "tilt" not in found and tilt > tilt_max:
            found["tilt"] = (f"acceleration needs a tilt of {math.degrees(tilt):.1f}° beyond "
                             f"the limit {lim.tilt_max_deg:g}° {where}")
    if "fence" in found:
        found.pop("stop", None)  # the path itself leaves: that is the one fence message
    return list(found.values())
