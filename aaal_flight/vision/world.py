"""From the pad pose in the follower body frame to the world frame, at the image time.

Pure functions: the caller supplies the follower pose *at the image's capture time*
(interpolated from telemetry or mocap), so the camera's latency does not turn into a position
error while the follower rotates.
"""

from __future__ import annotations

import numpy as np

from mocap.base.frames import quat_normalize, quat_to_rotmat, rotmat_to_quat


def pad_position_world(p_follower_enu_m: np.ndarray, q_follower_wxyz: np.ndarray,
                       p_pad_body_m: np.ndarray) -> np.ndarray:
    """``p_pad_world = p_follower(t_img) + R_body(t_img) · p_pad_in_body`` (world ENU, m).

    ``q_follower_wxyz``: scalar-first, body FLU → world ENU, at the image time.
    """
    r_wb = quat_to_rotmat(quat_normalize(np.asarray(q_follower_wxyz, dtype=float)))
    return np.asarray(p_follower_enu_m, dtype=float) + r_wb @ np.asarray(p_pad_body_m, float)


def pad_attitude_world(q_follower_wxyz: np.ndarray, r_body_pad: np.ndarray) -> np.ndarray:
    """Pad attitude, scalar-first quaternion pad → world ENU: ``R_world_body · R_body_pad``."""
    r_wb = quat_to_rotmat(quat_normalize(np.asarray(q_follower_wxyz, dtype=float)))
    return rotmat_to_quat(r_wb @ np.asarray(r_body_pad, dtype=float))
