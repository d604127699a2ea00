"""Frames and quaternions: the one place where ENU/FLU meets NED/FRD.

Inside the project the world frame is ENU (x east, y north, z up) and the body frame FLU
(x forward, y left, z up). PX4, MAVLink and MAVSDK speak NED/FRD. Both the MAVSDK vehicle link
and the stub vehicle convert through these functions, so a sign error here shows in one test.

Quaternions are scalar-first ``(w, x, y, z)``, unit, and rotate body vectors into the world
frame (``v_world = R(q) v_body``).
"""

from __future__ import annotations

import math

import numpy as np

# v_ned = _M_NED_ENU @ v_enu ; the map is its own inverse.
_M_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# v_flu = _M_FLU_FRD @ v_frd ; its own inverse too.
_M_FLU_FRD = np.diag([1.0, -1.0, -1.0])

# Constant quaternions of the two frame maps (scalar-first).
# ENU→NED: rotation of pi about the axis (1, 1, 0)/sqrt(2).
_Q_NED_ENU = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])
# FRD→FLU: rotation of pi about x.
_Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])


def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """Vector (position, velocity, acceleration) ENU → NED."""
    v = np.asarray(v_enu, dtype=float)
    return np.array([v[1], v[0], -v[2]])


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """Vector NED → ENU (the same swap: the map is an involution)."""
    return enu_to_ned(v_ned)


def flu_to_frd(v_flu: np.ndarray) -> np.ndarray:
    """Body vector (rates, body velocity) FLU → FRD."""
    v = np.asarray(v_flu, dtype=float)
    return np.array([v[0], -v[1], -v[2]])


def frd_to_flu(v_frd: np.ndarray) -> np.ndarray:
    """Body vector FRD → FLU."""
    return flu_to_frd(v_frd)


def quat_multiply(a_wxyz: np.ndarray, b_wxyz: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of scalar-first quaternions."""
    aw, ax, ay, az = a_wxyz
    bw, bx, by, bz = b_wxyz
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_normalize(q_wxyz: np.ndarray) -> np.ndarray:
    """Unit quaternion with ``w >= 0`` (one of the two signs, so comparisons are simple)."""
    q = np.asarray(q_wxyz, dtype=float)
    n = float(np.sqrt(q @ q))
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"cannot normalize quaternion {q!r}: norm {n}")
    q = q / n
    return -q if q[0] < 0 else q


def quat_to_rotmat(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit scalar-first quaternion (body → world)."""
    w, x, y, z = q_wxyz
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotmat_to_quat(r: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternion (``w >= 0``) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q))


def quat_enu_flu_to_ned_frd(q_enu_flu_wxyz: np.ndarray) -> np.ndarray:
    """Attitude FLU→ENU (ours) → FRD→NED (PX4's): ``q_ned_frd = q_ned_enu ⊗ q ⊗ q_flu_frd``."""
    return quat_normalize(quat_multiply(quat_multiply(_Q_NED_ENU, q_enu_flu_wxyz), _Q_FLU_FRD))


def quat_ned_frd_to_enu_flu(q_ned_frd_wxyz: np.ndarray) -> np.ndarray:
    """Attitude FRD→NED (PX4's) → FLU→ENU (ours); inverse of :func:`quat_enu_flu_to_ned_frd`."""
    # Both constant maps are rotations by pi, so each is its own inverse.
    return quat_normalize(quat_multiply(quat_multiply(_Q_NED_ENU, q_ned_frd_wxyz), _Q_FLU_FRD))


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading ENU (from east, counter-clockwise) → NED (from north, clockwise), in (-pi, pi]."""
    y = np.pi / 2 - yaw_enu_rad
    return float(np.arctan2(np.sin(y), np.cos(y)))


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """Heading NED → ENU, in (-pi, pi]; the same reflection as :func:`yaw_enu_to_ned`."""
    return yaw_enu_to_ned(yaw_ned_rad)


def tilt_rad(q_wxyz: np.ndarray) -> float:
    """Angle between the body z axis and the world z axis (valid in ENU/FLU and NED/FRD)."""
    w, x, y, z = q_wxyz
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    return float(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))


def yaw_of(q_wxyz: np.ndarray) -> float:
    """Heading of an attitude about the world z axis, in (-pi, pi] (ENU: from east,
    counter-clockwise, for an ENU/FLU quaternion)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def quat_from_yaw(yaw_rad: float) -> np.ndarray:
    """Level attitude with the given heading about the world z axis."""
    return np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])


def quat_step_body_rates(q_wxyz: tuple[float, float, float, float], wx: float, wy: float,
                         wz: float, dt_s: float) -> tuple[float, float, float, float]:
    """``q ⊗ exp(ω dt / 2)``, normalised: a body→world quaternion (scalar-first) turned for
    ``dt_s`` at the body rates ``(wx, wy, wz)`` rad/s (body FLU). Plain floats, no numpy: the
    plants call it at every physics step."""
    w, x, y, z = q_wxyz
    rn = math.sqrt(wx * wx + wy * wy + wz * wz) * dt_s
    if rn <= 1e-15:
        return w, x, y, z
    s = math.sin(rn / 2) / rn * dt_s
    dw, dx, dy, dz = math.cos(rn / 2), wx * s, wy * s, wz * s
    w, x, y, z = (w * dw - x * dx - y * dy - z * dz,
                  w * dx + x * dw + y * dz - z * dy,
                  w * dy - x * dz + y * dw + z * dx,
                  w * dz + x * dy - y * dx + z * dw)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n
