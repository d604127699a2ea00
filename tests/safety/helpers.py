"""A healthy supervisor input at time t, to be spoiled one field at a time by the tests."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from safety.messages import SupervisorInput

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def healthy(t: float, **changes: Any) -> SupervisorInput:
    """Hovering at (0, 0, 1.5) m, level, fresh data, links up, command = hover."""
    inp = SupervisorInput(
        t_s=t, p_enu_m=np.array([0.0, 0.0, 1.5]), v_enu_m_s=np.zeros(3), q_wxyz=LEVEL.copy(),
        cmd_q_wxyz=LEVEL.copy(), cmd_thrust_norm=0.5, cmd_t_s=t, t_pose_s=t, t_camera_s=t,
        t_marker_s=t, t_telemetry_s=t, t_attitude_s=t, t_heartbeat_s=t, t_flight_mode_s=t,
        battery_frac=0.9)
    return dataclasses.replace(inp, **changes)


class FakeClock:
    """The tests' clock: advanced by hand, never read from the system."""

    def __init__(self, t0: float = 10.0, period_s: float = 0.02) -> None:
        self.t = t0
        self.period_s = period_s

    def tick(self) -> float:
        self.t += self.period_s
        return self.t
