"""What the flight app gives the supervisor about the vehicle link: every stream has an age."""

from __future__ import annotations

import asyncio

import numpy as np

from aaal_flight.edges.vehicle_link import Telemetry, VehicleLink, VehicleLinkConfig
from aaal_flight.follower.records import link_alive, telemetry_time
from sim_stub.world import running_stub


def test_that_a_silent_attitude_ages_the_telemetry() -> None:
    # Before, only the position had a watchdog: a silent (or NaN, never taken) attitude stream
    # kept the last quaternion for ever.
    tel = Telemetry(t_position_s=10.0, t_attitude_s=7.0)
    assert telemetry_time(tel) == 7.0
    assert telemetry_time(Telemetry(t_position_s=10.0)) is None  # never came: lost
    assert telemetry_time(Telemetry(t_position_s=10.0, t_attitude_s=10.5)) == 10.0


def test_that_a_stale_heartbeat_or_a_dead_task_loses_the_link() -> None:
    tel = Telemetry(connected=True, t_heartbeat_s=10.0)
    assert link_alive(tel, True, 12.0, 3.0)
    assert not link_alive(tel, True, 13.5, 3.0)        # heartbeats stopped: mode is stale
    assert not link_alive(tel, False, 10.5, 3.0)       # a telemetry task died
    assert not link_alive(Telemetry(connected=True), True, 1.0, 3.0)  # never heard one


async def test_that_a_dead_telemetry_task_of_the_link_is_noticed() -> None:
    async with running_stub(vehicles=1, gps=True) as world:
        async with VehicleLink(VehicleLinkConfig(url=world.vehicles[0].mavsdk_url)) as link:
            await link.wait_until(lambda: link.telemetry.t_heartbeat_s is not None, 10, "hb")
            assert link.telemetry_tasks_alive()
            battery = next(t for t in link._tasks if t.get_name() == "telemetry-battery")
            battery.cancel()  # as if it had died: its part of the telemetry freezes
            await asyncio.sleep(0.05)
            assert not link.telemetry_tasks_alive()
            assert np.isfinite(link.telemetry.p_enu_m).all()  # the rest still flows
