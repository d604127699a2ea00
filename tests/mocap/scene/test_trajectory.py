"""The carrier trajectories' helpers (mocap/scene/trajectory.py)."""

from __future__ import annotations

import math

import pytest

from mocap.scene.trajectory import omega_max_rad_s


def test_that_omega_max_is_the_tilt_limit_on_the_circle():
    assert omega_max_rad_s(1.0, 50.0, 9.81) == pytest.approx(3.42, abs=0.005)
    w = omega_max_rad_s(1.5, 25.0, 9.80665)
    assert w * w * 1.5 == pytest.approx(9.80665 * math.tan(math.radians(25.0)))
