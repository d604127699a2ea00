"""Arena geofence: signed distance to the boundary, predicted (conflict) and actual (violation).

Plain floats, no numpy, so one check costs a few hundred nanoseconds inside the supervisor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from safety.config import FenceConfig


def inside_m(cfg: FenceConfig, x: float, y: float, z: float, floor: bool = True) -> float:
    """Signed distance (m) from the point (world ENU) to the fence: > 0 inside, < 0 outside.

    Distance to the nearest face (box, floor, ceiling) or to the wall (cylinder); NaN for a
    non-finite point (callers treat NaN as a breach: every comparison with it is false).
    ``floor=False`` leaves the floor out (the predicted check: see :func:`check`).
    """
    vertical = min(z - cfg.floor_m, cfg.ceiling_m - z) if floor else cfg.ceiling_m - z
    if cfg.shape == "box":
        horizontal = min(x - cfg.x_min_m, cfg.x_max_m - x, y - cfg.y_min_m, cfg.y_max_m - y)
    else:
        horizontal = cfg.radius_m - math.hypot(x - cfg.center_x_m, y - cfg.center_y_m)
    d = min(horizontal, vertical)
    return d if math.isfinite(x + y + z) else math.nan


def braking_distance_m(cfg: FenceConfig, speed_m_s: float,
                       k_v_per_s: float | None = None) -> float:
    """Distance to stop from ``speed_m_s``.

    Without ``k_v_per_s``: a constant deceleration ``brake_accel_m_s2``, |v|²/(2a). With it,
    the brake the supervisor really flies (``safety.fallback.brake``: a = −k_v·v, here capped
    at ``brake_accel_m_s2``): constant deceleration down to v₁ = a/k_v, then the exponential
    tail v₁/k_v. Below v₁ that is |v|/k_v — several times |v|²/(2a) at walking speeds, so a
    predicted-breach hold that assumed |v|²/(2a) would clear near the fence and the follower
    then overrun it into a breach.
    """
    a = cfg.brake_accel_m_s2
    if k_v_per_s is None:
        return speed_m_s * speed_m_s / (2.0 * a)
    v1 = a / k_v_per_s
    if speed_m_s <= v1:
        return speed_m_s / k_v_per_s
    return (speed_m_s * speed_m_s - v1 * v1) / (2.0 * a) + v1 / k_v_per_s


def predicted_point(cfg: FenceConfig, x: float, y: float, z: float, vx: float, vy: float,
                    vz: float, k_v_per_s: float | None = None,
                    a_enu_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
                    ) -> tuple[float, float, float]:
    """Where the follower would stop (world ENU, m): flying on for the lookahead (the reaction:
    ticks, link latency, the attitude coming round) under ``a_enu_m_s2``, then braking over
    :func:`braking_distance_m` (the hold law's when ``k_v_per_s`` is given) along the velocity
    it has then: p₁ = p + v·T + a·T²/2, v₁ = v + a·T, stop = p₁ + v̂₁·d_brake(|v₁|).

    ``a_enu_m_s2`` is the acceleration of the setpoint flown now (zero: at constant speed, as
    before). At constant speed the prediction came late for a follower accelerating at 40°
    of tilt toward the fence: its speed still grew from 2.6 to 3.4 m/s after the hold began,
    and it breached (``aaal faults``, fence_push q = 1); the floor's check counts the same
    reaction (``safety.floor.contact_predicted``).
    """
    t = cfg.lookahead_s
    ax, ay, az = a_enu_m_s2
    x1, y1, z1 = x + vx * t + 0.5 * ax * t * t, y + vy * t + 0.5 * ay * t * t, \
        z + vz * t + 0.5 * az * t * t
    vx1, vy1, vz1 = vx + ax * t, vy + ay * t, vz + az * t
    speed = math.sqrt(vx1 * vx1 + vy1 * vy1 + vz1 * vz1)
    if not speed > 0.0:
        return x1, y1, z1  # at rest (or NaN: the NaN propagates)
    k = braking_distance_m(cfg, speed, k_v_per_s) / speed
    return x1 + vx1 * k, y1 + vy1 * k, z1 + vz1 * k


@dataclass(frozen=True)
class FenceStatus:
    """Fence check of one tick (values for the log)."""

    inside_m: float  # signed distance of the position
    predicted_inside_m: float  # signed distance of the predicted stop point
    conflict: bool  # predicted stop point within the margin band (or beyond)
    violation: bool  # position outside the fence


def check(cfg: FenceConfig, x: float, y: float, z: float, vx: float, vy: float,
          vz: float, k_v_per_s: float | None = None,
          a_enu_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> FenceStatus:
    """Conflict and violation of the fence for a follower at p with velocity v (ENU);
    ``k_v_per_s``: the hold law's gain, for its braking distance; ``a_enu_m_s2``: the
    acceleration it flies during the reaction (:func:`predicted_point`).

    The predicted check (conflict) looks at the walls and the ceiling, not the floor: a
    descent toward a pad is the landing itself, and a pad near the ground put the predicted
    stop point of every landing below the floor's margin (a carrier standing on the floor was
    never landed on). The floor still counts for the actual breach."""
    d = inside_m(cfg, x, y, z)
    dp = inside_m(cfg, *predicted_point(cfg, x, y, z, vx, vy, vz, k_v_per_s, a_enu_m_s2),
                  floor=False)
    # `not (d >= 0)` so that NaN counts as a breach.
    return FenceStatus(d, dp, conflict=not (dp >= cfg.margin_m), violation=not (d >= 0.0))

