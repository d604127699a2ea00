"""Telemetry that queued while the app's loop was busy keeps the time the vehicle took it.

The camera source places a detection with the follower's attitude at the image's capture
time; samples stamped on arrival would all carry the time the loop woke up (vehicle_clock.py).
The stub world runs in its own thread, so it keeps sending while this loop is blocked.
"""

import asyncio
import time

import numpy as np
import pytest

from aaal_flight.edges.vehicle_link import VehicleLink, VehicleLinkConfig
from sim_stub.stub_thread import StubThread


@pytest.fixture
def stub_thread():
    stub = StubThread()
    stub.start()
    yield stub
    stub.stop()


async def test_that_samples_queued_behind_a_blocked_loop_keep_their_vehicle_times(stub_thread):
    vehicle = stub_thread.world.vehicles[0]
    got: list[tuple[float, float]] = []  # (stamp, arrival)
    link = VehicleLink(VehicleLinkConfig(url=vehicle.mavsdk_url),
                       on_attitude=lambda t, q: got.append((t, time.monotonic())))
    async with link:
        await link.wait_until(lambda: len(got) > 50, 10.0, "attitude samples")
        n0 = len(got)
        # the loop is busy until the stub thread (50 Hz) has sent 16 more: counted, not timed
        # (under load a fixed 0.3 s held 3 samples, not 15: the suite under load, 24 Dec 2026)
        sent0, t_block = vehicle.sent["ATTITUDE_QUATERNION"], time.monotonic()
        while (vehicle.sent["ATTITUDE_QUATERNION"] - sent0 < 16
               and time.monotonic() - t_block < 10.0):
            time.sleep(0.01)
        t_unblock = time.monotonic()
        await asyncio.sleep(0.05)
    # the samples taken during the block and handled after it (however slowly a starved
    # machine then handles them: no window of wall time)
    burst = [(t, a) for t, a in got[n0:] if t < t_unblock <= a]
    stamps = [t for t, _ in burst]
    assert len(burst) >= 12, (len(burst), got[n0:])  # 16 sent during the block
    assert stamps == sorted(stamps)
    # on arrival they would all be stamped within milliseconds of each other, and of the
    # moment the loop woke up; these keep the times they were taken during the block
    assert stamps[-1] - stamps[0] > 0.15
    assert burst[0][1] - stamps[0] > 0.15
    # … and the Telemetry the supervisor reads still follows the vehicle (arrival times)
    assert link.telemetry.t_attitude_s is not None and link.telemetry.t_position_s is not None
    assert link.telemetry_malformed == 0


async def test_that_a_nan_position_reaches_the_telemetry_but_not_the_history(stub_thread):
    vehicle = stub_thread.world.vehicles[0]
    got: list[float] = []
    link = VehicleLink(VehicleLinkConfig(url=vehicle.mavsdk_url),
                       on_position=lambda t, p, v: got.append(t))
    async with link:
        await link.wait_until(lambda: len(got) > 5, 10.0, "position samples")
        nan = float("nan")
        # the stub's next LOCAL_POSITION_NED carries NaN (a PX4 estimator without a solution)
        vehicle._msg_local_position_ned = lambda: vehicle.mav.local_position_ned_encode(
            vehicle._boot_ms(), nan, nan, nan, 0.0, 0.0, 0.0)
        await link.wait_until(lambda: bool(np.isnan(link.telemetry.p_enu_m).any()), 10.0,
                              "a NaN position")
        n = len(got)
        await asyncio.sleep(0.2)  # ~10 more NaN samples
        # the supervisor sees the NaN at once (STATE_INVALID); the camera history does not
        assert np.isnan(link.telemetry.p_enu_m).all()
        assert len(got) == n and link.telemetry_malformed == 0
