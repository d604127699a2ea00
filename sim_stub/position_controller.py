"""A PX4-like multicopter position controller: position/velocity/acceleration setpoints in,
attitude and normalized thrust out (world ENU, body FLU).

It is the cascade of PX4's ``PositionControl``: P on position → velocity setpoint (plus feed
forward, limited), PI on velocity → acceleration setpoint (plus feed forward), then the
acceleration is turned into a thrust direction and magnitude with a tilt limit, and the yaw
setpoint completes the attitude. The stub flies the carrier with it (offboard position
setpoints) and both vehicles in takeoff, hold and land. Pure: time is the ``dt_s`` argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mocap.base.frames import rotmat_to_quat

G_M_S2 = 9.80665


@dataclass(frozen=True)
class PositionGains:
    """Gains and limits, PX4's MPC_* parameters in SI units (see :func:`gains_from_params`)."""

    hover_thrust_norm: float = 0.5
    thrust_min_norm: float = 0.12
    thrust_max_norm: float = 1.0
    tilt_max_rad: float = math.radians(45.0)
    pos_p_xy: float = 0.95
    pos_p_z: float = 1.0
    vel_p_xy: float = 1.8
    vel_i_xy: float = 0.4
    vel_p_z: float = 4.0
    vel_i_z: float = 2.0
    vel_max_xy_m_s: float = 12.0
    vel_max_up_m_s: float = 3.0
    vel_max_down_m_s: float = 1.5
    integral_max_m_s2: float = 3.0


def gains_from_params(get) -> PositionGains:
    """Gains from a parameter getter (``ParamStore.get``), so PARAM_SET changes take effect."""
    return PositionGains(
        hover_thrust_norm=get("MPC_THR_HOVER"),
        thrust_min_norm=get("MPC_THR_MIN"),
        thrust_max_norm=get("MPC_THR_MAX"),
        tilt_max_rad=math.radians(get("MPC_TILTMAX_AIR")),
        pos_p_xy=get("MPC_XY_P"),
        pos_p_z=get("MPC_Z_P"),
        vel_p_xy=get("MPC_XY_VEL_P_ACC"),
        vel_i_xy=get("MPC_XY_VEL_I_ACC"),
        vel_p_z=get("MPC_Z_VEL_P_ACC"),
        vel_i_z=get("MPC_Z_VEL_I_ACC"),
        vel_max_xy_m_s=get("MPC_XY_VEL_MAX"),
        vel_max_up_m_s=get("MPC_Z_VEL_MAX_UP"),
        vel_max_down_m_s=get("MPC_Z_VEL_MAX_DN"),
    )


@dataclass(frozen=True)
class PositionSetpoint:
    """Setpoint in world ENU; a NaN component (or ``None``) is not controlled at that level.

    PX4 semantics: where a position is given it is tracked and the velocity is its feed
    forward; where only a velocity is given it is tracked; the acceleration is always feed
    forward. ``yaw_enu_rad`` NaN keeps the current heading.
    """

    p_enu_m: np.ndarray | None = None
    v_enu_m_s: np.ndarray | None = None
    a_enu_m_s2: np.ndarray | None = None
    yaw_enu_rad: float = math.nan


def _nan3(x: np.ndarray | None) -> np.ndarray:
    return np.full(3, np.nan) if x is None else np.asarray(x, dtype=float)


def attitude_from_accel(a_enu_m_s2: np.ndarray, yaw_enu_rad: float,
                        gains: PositionGains) -> tuple[np.ndarray, float, np.ndarray]:
    """Attitude (FLU→ENU, scalar-first) and normalized thrust that give ``a_enu_m_s2``.

    The specific force ``f = a + g e3`` sets the body z axis; its horizontal part is cut to
    the tilt limit (vertical kept, as PX4 prioritises altitude); thrust is linear in |f| with
    ``hover_thrust_norm`` at ``g``. Returns ``(q_wxyz, thrust_norm, a_applied_enu_m_s2)``.
    """
    f = np.asarray(a_enu_m_s2, dtype=float) + np.array([0.0, 0.0, G_M_S2])
    f[2] = max(f[2], 0.1 * G_M_S2)  # never command a thrust pointing down
    h = math.hypot(f[0], f[1])
    h_max = f[2] * math.tan(gains.tilt_max_rad)
    if h > h_max:
        f[:2] *= h_max / h
    thrust_norm = float(np.clip(gains.hover_thrust_norm * np.linalg.norm(f) / G_M_S2,
                                gains.thrust_min_norm, gains.thrust_max_norm))
    z_b = f / np.linalg.norm(f)
    x_c = np.array([math.cos(yaw_enu_rad), math.sin(yaw_enu_rad), 0.0])
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b)
    x_b = np.cross(y_b, z_b)
    q = rotmat_to_quat(np.column_stack([x_b, y_b, z_b]))
    return q, thrust_norm, f - np.array([0.0, 0.0, G_M_S2])


class PositionController:
    """PX4-like P/PI cascade; one :meth:`update` per physics step. Holds the PI integral."""

    def __init__(self, gains: PositionGains | None = None) -> None:
        self.gains = gains or PositionGains()
        self._v_int = np.zeros(3)

    def reset(self) -> None:
        self._v_int = np.zeros(3)

    def update(self, dt_s: float, p_enu_m: np.ndarray, v_enu_m_s: np.ndarray, yaw_enu_rad: float,
               sp: PositionSetpoint) -> tuple[np.ndarray, float]:
        """``(q_sp_wxyz FLU→ENU, thrust_norm)`` for setpoint ``sp`` at state ``p``, ``v``."""
        g = self.gains
        p = np.asarray(p_enu_m, dtype=float)
        v = np.asarray(v_enu_m_s, dtype=float)
        p_sp, v_ff, a_ff = _nan3(sp.p_enu_m), _nan3(sp.v_enu_m_s), _nan3(sp.a_enu_m_s2)
        k_p = np.array([g.pos_p_xy, g.pos_p_xy, g.pos_p_z])
        v_sp = np.where(np.isnan(p_sp), v_ff, k_p * (p_sp - p) + np.nan_to_num(v_ff))
        # limit the velocity setpoint like PX4: horizontal norm, and up/down separately
        h = math.hypot(v_sp[0], v_sp[1]) if not np.isnan(v_sp[:2]).any() else 0.0
        if h > g.vel_max_xy_m_s:
            v_sp[:2] *= g.vel_max_xy_m_s / h
        if not math.isnan(v_sp[2]):
            v_sp[2] = float(np.clip(v_sp[2], -g.vel_max_down_m_s, g.vel_max_up_m_s))
        k_v = np.array([g.vel_p_xy, g.vel_p_xy, g.vel_p_z])
        k_i = np.array([g.vel_i_xy, g.vel_i_xy, g.vel_i_z])
        e_v = np.where(np.isnan(v_sp), 0.0, v_sp - v)
        tracked = ~np.isnan(v_sp)
        self._v_int = np.where(tracked, np.clip(self._v_int + k_i * e_v * dt_s,
                                                -g.integral_max_m_s2, g.integral_max_m_s2), 0.0)
        a_sp = k_v * e_v + self._v_int + np.nan_to_num(a_ff)
        yaw = yaw_enu_rad if math.isnan(sp.yaw_enu_rad) else sp.yaw_enu_rad
        q, thrust, _ = attitude_from_accel(a_sp, yaw, g)
        return q, thrust
