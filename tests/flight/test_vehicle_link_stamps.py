"""Telemetry that queued while the app's loop was busy keeps the time the vehicle took it.

The camera source places a detection with the follower's attitude at the image's capture
time; samples stamped on arrival would all carry the time the loop woke up (vehicle_clock.py).
The stub world runs in its own thread, so it keeps sending while this loop is blocked.
"""

import asyncio
import time

import pytest

from aaal_flight.vehicle_link import VehicleLink, VehicleLinkConfig
from sim_stub.stub_thread import StubThread


@pytest.fixture
def stub_thread():
    stub = StubThread()
    stub.start()
    yield stub
    stub.stop()


async def test_that_samples_queued_behind_a_blocked_loop_keep_their_vehicle_times(stub_thread):
    url = stub_thread.world.vehicles[0].mavsdk_url
    got: list[tuple[float, float]] = []  # (stamp, arrival)
    link = VehicleLink(VehicleLinkConfig(url=url),
                       on_attitude=lambda t, q: got.append((t, time.monotonic())))
    async with link:
        await link.wait_until(lambda: len(got) > 50, 10.0, "attitude samples")
        n0 = len(got)
        time.sleep(0.3)  # the loop is busy; the stub thread keeps sending at 50 Hz
        await asyncio.sleep(0.05)
    burst = [(t, a) for t, a in got[n0:] if a - got[n0][1] < 0.02]  # handled in one go
    stamps = [t for t, _ in burst]
    assert len(burst) >= 8  # ~15 samples queued during the 0.3 s
    assert stamps == sorted(stamps) and all(t <= a for t, a in burst)
    # on arrival they would all be stamped within milliseconds of each other
    assert stamps[-1] - stamps[0] > 0.15
