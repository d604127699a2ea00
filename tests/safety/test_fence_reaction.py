"""The fence's predicted check counts the reaction under the acceleration being flown
(``safety.geofence.predicted_point``): ``aaal faults`` fence_push q = 1 breached the fence
when the follower, accelerating at 40° of tilt toward a carrier beyond it, kept gaining speed
(2.6 → 3.4 m/s) after the hold began."""

from __future__ import annotations

import math

import numpy as np

from safety import attitude, geofence
from safety.actions import Reason
from safety.config import FenceConfig, SafetyConfig
from safety.supervisor import Supervisor
from tests.safety.helpers import healthy

G = 9.81


def test_that_the_stop_point_flies_the_acceleration_for_the_lookahead():
    cfg = FenceConfig()
    t, k = cfg.lookahead_s, 1.5
    at_speed = geofence.predicted_point(cfg, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, k)
    assert geofence.predicted_point(cfg, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, k,
                                    (0.0, 0.0, 0.0)) == at_speed
    x, y, z = geofence.predicted_point(cfg, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, k, (8.0, 0.0, 0.0))
    v1 = 1.0 + 8.0 * t
    assert math.isclose(x, 1.0 * t + 0.5 * 8.0 * t * t
                        + geofence.braking_distance_m(cfg, v1, k), rel_tol=1e-12)
    assert (y, z) == (0.0, 1.0)


def _chase(sup: Supervisor, tau_s: float = 0.12, t_end_s: float = 6.0):
    """A point mass whose tilt follows the emitted setpoint's with a first-order lag (the
    attitude loop), at constant altitude, from rest at x = −2.33 m, the controller asking for
    40° of tilt toward +x all along (a carrier beyond the fence). Returns (max x, speed when
    the hold began, reasons seen)."""
    cmd = np.array(attitude.compose(0.0, math.radians(40.0), 0.0))  # thrust toward +x
    thrust = sup.cfg.limits.hover_thrust_norm / math.cos(math.radians(40.0))
    x, v, tilt, dt = -2.33, 0.0, 0.0, 0.002
    x_max, v_hold, seen = x, None, set()
    for i in range(int(t_end_s / dt)):
        if i % 10 == 0:  # the supervisor at 50 Hz
            out = sup.step(healthy(i * dt, p_enu_m=np.array([x, 0.0, 1.5]),
                                   v_enu_m_s=np.array([v, 0.0, 0.0]), cmd_q_wxyz=cmd,
                                   cmd_thrust_norm=thrust))
            seen |= set(out.triggers)
            if v_hold is None and Reason.FENCE_PREDICTED in out.triggers:
                v_hold = v
            w, qx, qy, qz = out.q_wxyz
            target = math.atan2(2.0 * (w * qy + qx * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        tilt += (target - tilt) * dt / tau_s
        v += G * math.tan(tilt) * dt
        x += v * dt
        x_max = max(x_max, x)
    return x_max, v_hold, seen


def test_that_a_hard_chase_toward_the_fence_is_held_before_it():
    cfg = SafetyConfig(fence=FenceConfig(x_max_m=0.8))
    x_max, v_hold, seen = _chase(Supervisor(cfg))
    assert Reason.FENCE_PREDICTED in seen and Reason.FENCE_BREACH not in seen
    assert x_max < cfg.fence.x_max_m
    assert v_hold is not None and v_hold < 2.0  # held early, not at 2.6 m/s as in the row
