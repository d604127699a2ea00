"""What the flight app gives the supervisor about the vehicle link: every stream has an age."""

from __future__ import annotations

import asyncio

import numpy as np

from aaal_flight.edges.vehicle_link import Telemetry, VehicleLink, VehicleLinkConfig
from aaal_flight.follower.records import link_status
from sim_stub.world import running_stub


def test_that_each_vehicle_stream_reaches_the_supervisor_with_its_own_time() -> None:
    # Before, the attitude was folded into the position's age and the heartbeat and the tasks
    # into ``connected``: the supervisor could not say which had failed.
    tel = Telemetry(t_position_s=10.0, t_attitude_s=7.0, t_heartbeat_s=9.0,
                    t_flight_mode_s=8.5, connected=True)
    ls = link_status(tel, tasks_alive=False, ground_link_ok=True)
    assert (ls.t_telemetry_s, ls.t_attitude_s, ls.t_heartbeat_s, ls.t_flight_mode_s) == (
        10.0, 7.0, 9.0, 8.5)
    assert ls.connected and not ls.telemetry_tasks_ok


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
