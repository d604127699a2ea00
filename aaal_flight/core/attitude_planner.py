"""Attitude planner: virtual acceleration u_a → planned attitude R_p and thrust (seed §2.1).

The follower can only accelerate along its body z axis, so the planner picks
``R_p e3 = u_a / ‖u_a‖`` with the commanded yaw, thrust ``t_c = m ‖u_a‖`` (eq. 3 with
``a_c = t_c/m``), and PX4's normalized thrust from the linear hover-thrust model
``thrust_norm = MPC_THR_HOVER · ‖u_a‖ / g``.

Before that it limits u_a to what the vehicle can do, in priority order (docs/control.md §5):

1. the vertical component, whole, inside [a_z_min, a_max] (altitude matters most near a pad);
2. the feed-forward part (gravity, disturbance compensation, carrier acceleration), whole
   where the tilt budget allows, else scaled to it;
3. the feedback part, scaled by the largest s ∈ [0, 1] that fits the tilt budget
   ‖u_h‖ ≤ min(tan θ_max · u_z, √(a_max² − u_z²)).

The difference between the applied and the wanted u_a is returned so the compensators can
stop integrating what the vehicle could not do (anti-windup).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mocap.base.frames import rotmat_to_quat
from mocap.base.tomlconf import bounds, positive

G_M_S2 = 9.81


@dataclass(frozen=True)
class VehicleModel:
    """The controller's model of the follower (it may differ from the real one)."""

    mass_kg: float = field(default=1.0, metadata=positive())
    hover_thrust_norm: float = field(default=0.5, metadata=bounds(0.05, 0.95))
    thrust_to_weight: float = field(default=2.0, metadata=bounds(1.05, 10.0))
    tilt_max_deg: float = field(default=45.0, metadata=bounds(1.0, 80.0))
    thrust_max_norm: float = field(default=1.0, metadata=bounds(0.1, 1.0))
    a_z_min_m_s2: float = field(default=2.0, metadata=positive())

    def __post_init__(self) -> None:
        if self.a_z_min_m_s2 >= self.a_max_m_s2:
            raise ValueError(f"a_z_min_m_s2 ({self.a_z_min_m_s2:g}) must be below the maximum "
                             f"acceleration ({self.a_max_m_s2:.2f} m/s²)")

    @property
    def a_max_m_s2(self) -> float:
        """The largest acceleration planned: the thrust-to-weight ratio, or the thrust cap
        through the hover-thrust model (thrust_norm = hover · a/g), whichever is lower."""
        return min(self.thrust_to_weight, self.thrust_max_norm / self.hover_thrust_norm) * G_M_S2


def limit_acceleration(u_ff: np.ndarray, u_fb: np.ndarray, vm: VehicleModel) -> np.ndarray:
    """The applied u_a from the feed-forward and feedback parts, limited as in the docstring."""
    a_max = vm.a_max_m_s2
    u_z = min(max(float(u_ff[2] + u_fb[2]), vm.a_z_min_m_s2), a_max)
    h_max = min(math.tan(math.radians(vm.tilt_max_deg)) * u_z,
                math.sqrt(max(a_max * a_max - u_z * u_z, 0.0)))
    fx, fy = float(u_ff[0]), float(u_ff[1])
    bx, by = float(u_fb[0]), float(u_fb[1])
    wx, wy = fx + bx, fy + by
    if wx * wx + wy * wy <= h_max * h_max:
        return np.array([wx, wy, u_z])
    nf2 = fx * fx + fy * fy
    if nf2 >= h_max * h_max:
        c = h_max / math.sqrt(nf2) if nf2 > 0.0 else 0.0
        return np.array([c * fx, c * fy, u_z])
    # largest s with ‖f + s b‖ = h_max: s² b·b + 2 s f·b + f·f − h² = 0, positive root
    bb = bx * bx + by * by
    fb = fx * bx + fy * by
    s = (-fb + math.sqrt(fb * fb - bb * (nf2 - h_max * h_max))) / bb
    s = min(max(s, 0.0), 1.0)
    return np.array([fx + s * bx, fy + s * by, u_z])


def plan_attitude(u_a: np.ndarray, yaw_rad: float, vm: VehicleModel
                  ) -> tuple[np.ndarray, float, float]:
    """``(q_wxyz, thrust_n, thrust_norm)`` for an already limited u_a (ENU, m/s², u_z > 0).

    ``q_wxyz`` is R_p (body FLU → world ENU) with ``R_p e3 ∥ u_a`` and the body x axis in the
    vertical plane of heading ``yaw_rad`` (ENU, from east, counter-clockwise).
    """
    ux, uy, uz = float(u_a[0]), float(u_a[1]), float(u_a[2])
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    zx, zy, zz = ux / n, uy / n, uz / n  # b3
    # As PX4's bodyzToAttitude: b1 = y_c × b3 with y_c the horizontal left of the heading, so
    # b1 stays in the vertical plane of the heading; safe because u_z > 0 keeps b3 off y_c.
    # (Scalar math: np.cross costs more than the whole rest of the step.)
    cx, cy = -math.sin(yaw_rad), math.cos(yaw_rad)  # y_c = (cx, cy, 0)
    xx, xy, xz = cy * zz, -cx * zz, cx * zy - cy * zx
    m = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / m, xy / m, xz / m  # b1
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx  # b2 = b3 × b1
    r_p = np.array([[xx, yx, zx], [xy, yy, zy], [xz, yz, zz]])
    thrust_n = vm.mass_kg * n
    thrust_norm = min(max(vm.hover_thrust_norm * n / G_M_S2, 0.0), 1.0)
    return rotmat_to_quat(r_p), thrust_n, thrust_norm
