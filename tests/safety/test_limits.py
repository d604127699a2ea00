"""The command limits (safety/limits.py) on their own: bounds first, then rates, and which
flag says what was changed."""

from __future__ import annotations

import math

import pytest

from safety.limits import Setpoint, shape

LIMITS = dict(tilt_max_rad=0.5, thrust_min=0.1, thrust_max=0.9, tilt_rate_rad_s=2.0,
              yaw_rate_rad_s=0.5, thrust_rate_per_s=1.0)


@pytest.mark.parametrize("thrust, bound", [(0.02, 0.1), (0.95, 0.9)])
def test_that_a_thrust_outside_its_interval_is_clamped_and_flagged(thrust, bound):
    out = shape(Setpoint(0.0, 0.0, 0.0, thrust), None, 0.02, **LIMITS)
    assert out.setpoint.thrust == bound
    assert out.thrust_limited
    assert not (out.tilt_limited or out.rate_limited)


@pytest.mark.parametrize("prev_yaw, target_yaw, expected", [
    (0.0, 1.0, 0.05),  # 0.5 rad/s for 0.1 s toward the target
    (0.2, -1.0, 0.15),
    # across ±π the short way round: from 3.1 rad on to 3.15 rad, i.e. 3.15 − 2π
    (3.1, -3.1, 3.15 - 2.0 * math.pi),
])
def test_that_the_yaw_rate_limit_steps_toward_the_target_the_short_way(prev_yaw, target_yaw,
                                                                       expected):
    prev = Setpoint(0.0, 0.0, prev_yaw, 0.5)
    out = shape(Setpoint(0.0, 0.0, target_yaw, 0.5), prev, 0.1, **LIMITS)
    assert out.setpoint.yaw == pytest.approx(expected)
    assert out.rate_limited
    assert not (out.tilt_limited or out.thrust_limited)


def test_that_a_yaw_step_within_the_rate_is_not_flagged():
    prev = Setpoint(0.0, 0.0, 0.0, 0.5)
    out = shape(Setpoint(0.0, 0.0, 0.04, 0.5), prev, 0.1, **LIMITS)
    assert out.setpoint.yaw == pytest.approx(0.04)
    assert not out.rate_limited
