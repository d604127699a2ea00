"""Shared helpers for the vision tests: poses of a follower above the pad."""

from __future__ import annotations

import numpy as np

from mocap.base.frames import quat_multiply


def q_axis_angle(axis: tuple[float, float, float], angle_rad: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return np.concatenate([[np.cos(angle_rad / 2)], np.sin(angle_rad / 2) * a])


def follower_above(p_pad: np.ndarray, q_pad: np.ndarray, offset_enu: np.ndarray,
                   tilt_rad: float, yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Follower position/attitude: ``offset_enu`` from the pad, yawed then tilted about a
    horizontal axis (the tilt a quadrotor has while accelerating)."""
    q = quat_multiply(q_axis_angle((0, 0, 1), yaw_rad), q_axis_angle((1, 0.3, 0), tilt_rad))
    return np.asarray(p_pad, float) + np.asarray(offset_enu, float), q
