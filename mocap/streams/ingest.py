"""Checks where mocap poses enter: Y-up → ENU, and rejection of implausible samples.

Y-up systems (OptiTrack Motive's default, many Vicon/Qualisys setups) stream a right-handed
frame with y up. With the arena's x axis east, the mocap frame's z axis points south, so
``p_enu = (x, -z, y)``: a rotation of +90° about x. Rigid bodies created level and facing +x
in such a system carry the same convention in their body frame, so the attitude is conjugated
by that rotation on both sides (world and body), giving body FLU → world ENU.

Plausibility limits follow crazyswarm's ``dynamicsConfigurations`` in motion_capture_tracking
(per-axis speed, angular rate, roll/pitch bound, tracking-quality threshold), plus a bound on
the position step of one sample, which catches a swapped marker set. The checks hold across
gaps: past ``reset_after_s`` only the per-sample step bound is dropped (a body may really have
moved far while occluded); the speed and angular-rate bounds still hold against the last accepted
sample over the whole gap, so a stream that resumes somewhere impossible stays refused until the
pose is re-acquired explicitly (:meth:`mocap.streams.tracker.PoseTracker.reacquire`).
``max_future_s`` is the tracker's bound on capture times ahead of the receive clock (kept in this
section so one TOML table holds every ingest limit). Pure: both functions take the samples and
return values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from mocap.base.frames import quat_multiply, quat_normalize, tilt_rad
from mocap.base.tomlconf import bounds, positive
from mocap.streams.schema import PoseMessage

# Rotation Y-up → ENU: +90° about x (scalar-first), and its inverse.
_Q_ENU_YUP = np.array([math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0])
_Q_YUP_ENU = np.array([math.sqrt(0.5), -math.sqrt(0.5), 0.0, 0.0])


def yup_vec_to_enu(v_yup: tuple[float, float, float]) -> tuple[float, float, float]:
    """Vector in a right-handed Y-up mocap frame (x east) → ENU."""
    x, y, z = v_yup
    return (float(x), float(-z), float(y))


def yup_quat_to_enu_flu(q_yup_wxyz: tuple[float, float, float, float]
                        ) -> tuple[float, float, float, float]:
    """Scalar-first attitude of a Y-up body in a Y-up world → body FLU in world ENU."""
    q = quat_multiply(quat_multiply(_Q_ENU_YUP, np.asarray(q_yup_wxyz, float)), _Q_YUP_ENU)
    return tuple(float(c) for c in quat_normalize(q))  # type: ignore[return-value]


def yup_to_enu(msg: PoseMessage) -> PoseMessage:
    """A pose message whose fields are in Y-up convention, converted to ENU/FLU."""
    return replace(msg, p_enu_m=yup_vec_to_enu(msg.p_enu_m),
                   q_wxyz=yup_quat_to_enu_flu(msg.q_wxyz),
                   v_enu_m_s=None if msg.v_enu_m_s is None else yup_vec_to_enu(msg.v_enu_m_s))


@dataclass(frozen=True)
class PlausibilityConfig:
    """Limits of a plausible sample relative to the last accepted one of the same body.

    Defaults suit a small quadrotor landing on a carrier: looser than crazyswarm's Crazyflie
    values (2/2/3 m/s, 20 rad/s, 1.4 rad) because the carrier itself moves.
    """

    max_speed_xy_m_s: float = field(default=8.0, metadata=positive())
    max_speed_z_m_s: float = field(default=5.0, metadata=positive())
    max_angular_rate_rad_s: float = field(default=20.0, metadata=positive())
    max_tilt_deg: float = field(default=80.0, metadata=bounds(0.0, 180.0, lo_open=True))
    max_step_m: float = field(default=0.5, metadata=positive())
    min_quality: float = field(default=0.0, metadata=bounds(0.0, 1.0))
    reject_occluded: bool = True
    # Past this silence the per-sample step bound is not applied (the speed bounds still are).
    reset_after_s: float = field(default=0.5, metadata=positive())
    # A capture time this far ahead of the receive clock is refused by the tracker: on one
    # machine capture is never after receipt; a bridge on another computer re-bases its times
    # to within a few ms.
    max_future_s: float = field(default=0.05, metadata=bounds(0.0, 1.0))


class PlausibilityCheck:
    """Callable ingest check for :class:`mocap.streams.tracker.PoseTracker` (``None`` = accept)."""

    def __init__(self, cfg: PlausibilityConfig | None = None) -> None:
        self.cfg = cfg or PlausibilityConfig()
        self._max_tilt_rad = math.radians(self.cfg.max_tilt_deg)

    def __call__(self, prev: PoseMessage | None, msg: PoseMessage) -> str | None:
        c = self.cfg
        if c.reject_occluded and msg.occluded:
            return "occluded"
        if msg.quality < c.min_quality:
            return "quality"
        if tilt_rad(np.asarray(msg.q_wxyz)) > self._max_tilt_rad:
            return "tilt"
        if prev is None:
            return None
        dt = msg.t_capture_s - prev.t_capture_s
        if dt <= 0:
            return None  # ordering is the tracker's job
        d = np.subtract(msg.p_enu_m, prev.p_enu_m)
        if dt <= c.reset_after_s and float(np.linalg.norm(d)) > c.max_step_m:
            return "step"
        if float(np.hypot(d[0], d[1])) / dt > c.max_speed_xy_m_s:
            return "speed_xy"
        if abs(float(d[2])) / dt > c.max_speed_z_m_s:
            return "speed_z"
        # Rotation angle between the two attitudes: 2 acos|<q1, q2>|.
        dot = abs(float(np.dot(msg.q_wxyz, prev.q_wxyz)))
        if 2.0 * math.acos(min(1.0, dot)) / dt > c.max_angular_rate_rad_s:
            return "angular_rate"
        return None

