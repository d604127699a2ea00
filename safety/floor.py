"""The vehicle near the ground: predicted floor / pad contact, the descent-rate limit by
height and the check before the blind touchdown (q = 2, seed eq. 12).

Pure: every function takes the follower's state (world ENU) and the pad's estimate and
returns numbers or a reason; no clock, no I/O. The *surface* under the follower is the pad's
height when the follower is within ``carrier_radius_m`` (the carrier's top) of the pad's
estimate horizontally and above it, else the arena floor (``floor_z_m``). Height and closing
speed are taken against it (closing > 0: the gap shrinks); the pad moves, the floor does not.

Before, nothing protected the floor or bounded the descent: a 4 m/s descent at 0.08 thrust got
only LIMIT down to z = 0 and LAND after the impact (issue 18, item 12).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from safety.config import FloorConfig

G_M_S2 = 9.81


@dataclass(frozen=True)
class Surface:
    """The surface under the follower: which, the height above it, the closing speed."""

    name: str  # "pad" or "floor"
    height_m: float
    closing_m_s: float  # −(v_f,z − v_surface,z): positive when the gap shrinks
    offset_m: float  # horizontal distance to the pad's centre (nan over the floor)


def surface_under(cfg: FloorConfig, p_enu_m: tuple[float, float, float],
                  v_enu_m_s: tuple[float, float, float],
                  pad_p_enu_m: tuple[float, float, float] | None,
                  pad_v_enu_m_s: tuple[float, float, float] | None) -> Surface:
    """The pad if the follower is over it (horizontally within ``carrier_radius_m``, not below
    its top), else the floor. A non-finite pad estimate counts as no pad."""
    px, py, pz = p_enu_m
    vz = v_enu_m_s[2]
    if pad_p_enu_m is not None and pad_v_enu_m_s is not None \
            and math.isfinite(sum(pad_p_enu_m) + sum(pad_v_enu_m_s)):
        off = math.hypot(px - pad_p_enu_m[0], py - pad_p_enu_m[1])
        h = pz - pad_p_enu_m[2]
        if off <= cfg.carrier_radius_m and h >= 0.0:
            return Surface("pad", h, -(vz - pad_v_enu_m_s[2]), off)
    return Surface("floor", pz - cfg.floor_z_m, -vz, math.nan)


def slow_distance_m(v_m_s: float, v_end_m_s: float, k_v_per_s: float, a_cap_m_s2: float
                    ) -> float:
    """Distance the supervisor's brake (``safety.fallback.brake``: a = −k_v·v, capped at
    ``a_cap``) needs to slow from ``v`` to ``v_end`` (both ≥ 0): constant deceleration down to
    v₁ = a_cap/k_v, then the linear law's (v − v_end)/k_v."""
    if v_m_s <= v_end_m_s:
        return 0.0
    v1 = a_cap_m_s2 / k_v_per_s
    if v_m_s <= v1:
        return (v_m_s - v_end_m_s) / k_v_per_s
    d = (v_m_s * v_m_s - max(v1, v_end_m_s) ** 2) / (2.0 * a_cap_m_s2)
    if v_end_m_s < v1:
        d += (v1 - v_end_m_s) / k_v_per_s
    return d


def contact_predicted(cfg: FloorConfig, s: Surface, k_v_per_s: float,
                      az_m_s2: float = 0.0) -> bool:
    """Would the follower reach the surface faster than ``contact_speed_max_m_s``?

    For ``lookahead_s`` (the reaction: thrust and attitude come up at their rates) it flies on
    under the vertical acceleration ``az`` (world ENU, up) of the setpoint it is flying now —
    a follower falling at minimum thrust gains g·(1 − T/T_hover)·lookahead meanwhile, which a
    prediction at constant speed missed (``aaal faults``, descent_to_floor) — then it brakes as
    the hold does with at most ``brake_accel_m_s2``; the contact is unsafe when that still
    leaves it faster than the contact speed at h = 0. The surface's own acceleration is
    neglected."""
    v_max = cfg.contact_speed_max_m_s
    t, a_close = cfg.lookahead_s, -az_m_s2
    v, h = s.closing_m_s, s.height_m
    h1 = h - v * t - 0.5 * a_close * t * t
    v1 = v + a_close * t
    if h1 <= 0.0:  # contact within the reaction time, at √(v² + 2·a·h)
        return v * v + 2.0 * a_close * max(h, 0.0) > v_max * v_max
    if not v1 > v_max:
        return False
    return h1 < slow_distance_m(v1, v_max, k_v_per_s, cfg.brake_accel_m_s2)


def hold_needed(cfg: FloorConfig, s: Surface, k_v_per_s: float, *, az_now_m_s2: float,
                holding: bool, az_cmd_m_s2: float | None) -> bool:
    """FLOOR_PREDICTED: a contact predicted under the setpoint flown now (``az_now``); or,
    already holding, under the controller's command (``az_cmd``, None: garbage): released
    now, a command still driving down (a controller or estimate gone wrong) would fall again,
    so the hold stays until the command itself would not end in a contact conflict (as the
    fence's hold does)."""
    if contact_predicted(cfg, s, k_v_per_s, az_now_m_s2):
        return True
    return holding and (az_cmd_m_s2 is None
                        or contact_predicted(cfg, s, k_v_per_s, az_cmd_m_s2))


def descent_allowed_m_s(cfg: FloorConfig, height_m: float) -> float:
    """The descent-rate limit at ``height_m`` above the surface: ``contact_speed_max_m_s`` at
    the surface, growing linearly to ``descent_max_m_s`` at ``descent_slow_height_m``."""
    h = min(max(height_m, 0.0), cfg.descent_slow_height_m)
    lo, hi = cfg.contact_speed_max_m_s, cfg.descent_max_m_s
    return lo + (hi - lo) * h / cfg.descent_slow_height_m


def descent_thrust_norm(cfg: FloorConfig, s: Surface, *, k_v_per_s: float,
                        hover_thrust_norm: float, tilt_rad: float) -> float | None:
    """The least thrust that brakes a descent beyond the limit back toward it, or None when
    the descent is within the limit. The upward acceleration k_v·(excess), capped at
    ``brake_accel_m_s2``, is that of the hold's brake (``safety.fallback.brake``) on the
    excess only; through the hover-thrust model at the command's tilt."""
    excess = s.closing_m_s - descent_allowed_m_s(cfg, s.height_m)
    if not excess > 0.0:
        return None
    a_up = min(k_v_per_s * excess, cfg.brake_accel_m_s2)
    return hover_thrust_norm * (G_M_S2 + a_up) / (G_M_S2 * math.cos(tilt_rad))


def touchdown_blocked(cfg: FloorConfig, p_enu_m: tuple[float, float, float],
                      v_enu_m_s: tuple[float, float, float],
                      pad_p_enu_m: tuple[float, float, float] | None,
                      pad_v_enu_m_s: tuple[float, float, float] | None, *,
                      holding: bool = False) -> str | None:
    """Why the blind touchdown (q = 2: ~0.6 × hover thrust, pose watchdogs off) must not start
    now, or None: the follower must be over the pad (horizontal offset ≤
    ``touchdown_offset_max_m``), close above it (0 ≤ height ≤ ``touchdown_height_max_m``)
    and closing no faster than ``touchdown_closing_max_m_s`` (nor rising away from it), and
    the supervisor not holding or landing at its last tick (``holding``: a follower braked
    onto the carrier's edge by a hold once passed the other checks, sitting still, and the
    set-down that followed slid off the pad: ``aaal faults``, descent_to_floor)."""
    if holding:
        return "supervisor holding"
    if not math.isfinite(sum(p_enu_m) + sum(v_enu_m_s)):
        return "follower state not finite"
    if pad_p_enu_m is None or pad_v_enu_m_s is None \
            or not math.isfinite(sum(pad_p_enu_m) + sum(pad_v_enu_m_s)):
        return "no pad estimate"
    off = math.hypot(p_enu_m[0] - pad_p_enu_m[0], p_enu_m[1] - pad_p_enu_m[1])
    h = p_enu_m[2] - pad_p_enu_m[2]
    closing = -(v_enu_m_s[2] - pad_v_enu_m_s[2])
    if off > cfg.touchdown_offset_max_m:
        return f"offset {off:.2f} m from the pad"
    if not 0.0 <= h <= cfg.touchdown_height_max_m:
        return f"height {h:.2f} m above the pad"
    if abs(closing) > cfg.touchdown_closing_max_m_s:
        return f"closing at {closing:.2f} m/s"
    return None


def clear_velocity(cfg: FloorConfig, p_enu_m: tuple[float, float, float],
                   pad_p_enu_m: tuple[float, float, float] | None,
                   pad_v_enu_m_s: tuple[float, float, float] | None
                   ) -> tuple[float, float] | None:
    """The horizontal velocity (world ENU) that takes the follower clear of the carrier before
    PX4's land, or None when the land may go straight down from where the follower is.

    PX4's LAND descends vertically. A follower within ``carrier_radius_m + land_clearance_m``
    of the pad horizontally comes down on the carrier's top or its edge (``aaal faults``,
    fence_push q = 0: held 0.59 m beside a hovering carrier, the operator's Ctrl-C, PX4 landed
    it on the carrier's edge, an off-pad crash). It first moves away from the pad at
    ``clear_speed_m_s`` relative to it (away from the pad's centre; straight over it, against
    the pad's motion, or east when the pad is still). None when it is clear already, when it
    is on the pad's touchdown envelope (over the pad within ``touchdown_offset_max_m``, at
    most ``touchdown_height_max_m`` above it: the land sets it down on the pad), or when
    nothing finite is known of the pad."""
    if pad_p_enu_m is None or pad_v_enu_m_s is None \
            or not math.isfinite(sum(p_enu_m) + sum(pad_p_enu_m) + sum(pad_v_enu_m_s)):
        return None
    dx, dy = p_enu_m[0] - pad_p_enu_m[0], p_enu_m[1] - pad_p_enu_m[1]
    off = math.hypot(dx, dy)
    if off >= cfg.carrier_radius_m + cfg.land_clearance_m:
        return None
    if off <= cfg.touchdown_offset_max_m \
            and 0.0 <= p_enu_m[2] - pad_p_enu_m[2] <= cfg.touchdown_height_max_m:
        return None
    pvx, pvy = pad_v_enu_m_s[0], pad_v_enu_m_s[1]
    if off > 1e-3:
        ux, uy = dx / off, dy / off
    elif math.hypot(pvx, pvy) > 0.1:
        ux, uy = -pvx / math.hypot(pvx, pvy), -pvy / math.hypot(pvx, pvy)
    else:
        ux, uy = 1.0, 0.0
    return pvx + cfg.clear_speed_m_s * ux, pvy + cfg.clear_speed_m_s * uy
