"""FaultySource: each mode changes what the app sees exactly as the matrix row says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aaal_flight.core.types import TargetMeasurement
from aaal_flight.harness.faults.catalogue import FAULTS, FAULTS_BY_NAME, SOURCE_FAULTS
from aaal_flight.harness.faults.injectors import FaultySource
from aaal_flight.loop.messages import SourceStatus


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class ScriptedSource:
    """Stands in for the mocap system (cannot exist here): one pose per ``tick``."""

    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock
        self.pending: list[TargetMeasurement] = []
        self.t_pose_s: float | None = None

    def tick(self) -> None:
        t = self.clock()
        self.pending.append(TargetMeasurement(t_meas_s=t, p_enu_m=np.array([t, 0.0, 1.0])))

    def drain(self) -> list[TargetMeasurement]:
        out, self.pending = self.pending, []
        if out:
            self.t_pose_s = out[-1].t_meas_s
        return out

    def status(self) -> SourceStatus:
        return SourceStatus(t_pose_s=self.t_pose_s, t_camera_s=self.clock(),
                            t_marker_s=self.t_pose_s)

    async def start(self) -> None: ...

    async def stop(self) -> None: ...


def run(mode: str, seconds: float = 1.0, dt: float = 0.01, **kw):
    clock = FakeClock()
    inner = ScriptedSource(clock)
    src = FaultySource(inner, mode, clock, **kw)
    for _ in range(10):  # healthy before the fault
        clock.t += dt
        inner.tick()
        assert len(src.drain()) == 1
    t_fault = clock()
    last_before = src.status().t_pose_s
    src.activate(t_fault)
    got: list[tuple[float, list[TargetMeasurement], SourceStatus]] = []
    for _ in range(round(seconds / dt)):
        clock.t += dt
        inner.tick()
        got.append((clock(), src.drain(), src.status()))
    return t_fault, last_before, got


def test_that_a_healthy_source_passes_through_until_activated():
    clock = FakeClock()
    inner = ScriptedSource(clock)
    src = FaultySource(inner, "off", clock)
    inner.tick()
    out = src.drain()
    assert len(out) == 1 and out[0].t_meas_s == clock()
    assert src.status().t_pose_s == clock()


@pytest.mark.parametrize("mode", ["off", "stuck"])
def test_that_off_and_stuck_freeze_the_pose_time(mode):
    _, before, got = run(mode)
    for _, out, st in got:
        assert st.t_pose_s == before
        # stuck: the same old sample again, never a new capture time
        assert all(m.t_meas_s <= before for m in out)
    if mode == "stuck":
        assert sum(len(o) for _, o, _ in got) == len(got)
    else:
        assert sum(len(o) for _, o, _ in got) == 0


def test_that_garbage_keeps_times_and_moves_the_pad_by_metres():
    _, _, got = run("garbage", garbage_m=2.0)
    offsets = [float(np.linalg.norm(m.p_enu_m - [t, 0.0, 1.0])) for t, out, _ in got for m in out]
    assert len(offsets) == len(got)
    assert max(offsets) > 1.0 and max(offsets) <= 2.0 * math.sqrt(3) + 1e-9
    assert all(st.t_pose_s == t for t, _, st in got)


def test_that_nan_mode_delivers_non_finite_positions_with_fresh_times():
    _, _, got = run("nan")
    assert all(not np.isfinite(m.p_enu_m).any() for _, out, _ in got for m in out)
    assert all(st.t_pose_s == t for t, _, st in got)


def test_that_delayed_mode_releases_each_sample_after_the_delay_with_its_capture_time():
    _, _, got = run("delayed", delay_s=0.2)
    released = [(t, m.t_meas_s) for t, out, _ in got for m in out]
    assert released, "nothing released"
    assert all(t - tm >= 0.2 - 1e-9 for t, tm in released)
    assert all(t - tm < 0.2 + 0.011 for t, tm in released)
    ages = [t - st.t_pose_s for t, _, st in got[30:]]
    assert min(ages) >= 0.2 - 1e-9


def test_that_intermittent_mode_has_gaps_shorter_than_the_pose_abort_age():
    _, _, got = run("intermittent", seconds=2.0, gap_s=0.25, period_s=0.5)
    ages = [t - st.t_pose_s for t, _, st in got]
    assert max(ages) == pytest.approx(0.25, abs=0.011)
    assert sum(1 for _, out, _ in got if out) == pytest.approx(len(got) / 2, abs=2)


def test_that_marker_lost_freezes_marker_and_pose_but_frames_go_on():
    _, before, got = run("marker_lost")
    for t, out, st in got:
        assert not out
        assert st.t_marker_s == before and st.t_pose_s == before
        assert st.t_camera_s == t


def test_that_every_source_fault_row_names_a_known_mode():
    assert set(SOURCE_FAULTS.values()) <= set(FaultySource.MODES)
    assert set(SOURCE_FAULTS) <= set(FAULTS_BY_NAME)
    with pytest.raises(ValueError, match="mode"):
        FaultySource(ScriptedSource(FakeClock()), "melted")


def test_that_every_row_states_an_action_and_a_positive_bound():
    for f in FAULTS:
        assert f.expected_action and f.accept and f.bound_s > 0
