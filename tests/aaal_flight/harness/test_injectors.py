"""The fault matrix's pose injector: garbage on the wire meets the mocap source's real
tracker, so the jump flag (POSE_SUSPECT) the app would raise is raised here too."""

from __future__ import annotations

import numpy as np

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.edges.pose_sources import MocapStatus
from aaal_flight.harness.faults.injectors import FaultySource
from mocap.streams.ingest import PlausibilityConfig


class _Mocap:
    """A carrier hovering at (0, 0, 1) sampled at 100 Hz: the real source's drain/status."""

    def __init__(self, clock) -> None:
        self.clock, self.t_last = clock, 0.0

    def drain(self) -> list[TargetMeasurement]:
        out = []
        while self.t_last + 0.01 <= self.clock.t:
            self.t_last += 0.01
            out.append(TargetMeasurement(t_meas_s=self.t_last, p_enu_m=np.array([0., 0., 1.])))
        return out

    def status(self) -> MocapStatus:
        return MocapStatus(t_pose_s=self.t_last)


class _Clock:
    t = 0.0

    def __call__(self) -> float:
        return self.t


def test_that_garbage_poses_flag_the_stream_as_jumping():
    clock = _Clock()
    src = FaultySource(_Mocap(clock), "garbage", clock, garbage_m=2.0, seed=3,
                       plausibility=PlausibilityConfig())
    for _ in range(50):  # real samples first: nothing suspect
        clock.t += 0.01
        src.drain()
    assert src.status().suspect() is None
    src.activate(clock.t)
    flagged = None
    for i in range(100):
        clock.t += 0.01
        src.drain()
        if flagged is None and src.status().suspect() == "jump":
            flagged = i
    assert src.rejected > 0
    assert flagged is not None and flagged < 10  # within the first ~0.1 s of garbage
