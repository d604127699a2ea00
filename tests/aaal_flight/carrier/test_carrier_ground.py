"""Carrier flight with the ground link: real mosquitto, real MAVSDK, the stub carrier.

The carrier waits at its start point until the operator's ``start_landing`` (the start event
that synchronises it with the follower's landing), publishes its state, and an ``abort``
stops it into Hold.
"""

from __future__ import annotations

import argparse
import asyncio

from aaal_flight.carrier.plan import CarrierFlightConfig
from aaal_flight.commands.carrier import _fly
from aaal_flight.ground.link import GroundLink
from aaal_flight.ground.schema import command_payload
from mocap.scene.trajectory import CarrierConfig
from sim_stub.px4_modes import FlightMode
from sim_stub.world import running_stub
from tests.aaal_flight.ground.conftest import Broker, broker  # noqa: F401 - the fixture
from tests.aaal_flight.ground.test_link_broker import operator

OP = "0a" * 8  # the test operator's console session

CIRCLE = CarrierConfig(kind="circle", center_enu_m=(0.0, 0.0, 1.5), radius_m=1.0,
                       omega_rad_s=0.6, ramp_s=2.0)


async def test_that_the_operator_starts_and_aborts_the_carrier(broker: Broker):  # noqa: F811
    ground = GroundLink(broker.link_config(telemetry_rate_hz=20.0))
    async with running_stub(vehicles=2, gps=True) as world, operator(broker) as op:
        carrier = world.vehicle("carrier")
        args = argparse.Namespace(connect=carrier.mavsdk_url, system_id=carrier.cfg.system_id,
                                  wait_start=True, duration_s=30.0)
        flight = asyncio.create_task(_fly(args, CIRCLE, CarrierFlightConfig(), ground))
        ready = await op.wait_for("event", lambda d: d["kind"] == "ready", timeout_s=20.0)
        # waiting at the start point: not moving along the circle before the start event
        await asyncio.sleep(0.5)
        assert carrier.sim.mode is FlightMode.OFFBOARD
        assert abs(carrier.sim.state.p_enu_m[0] - 1.0) < 0.15
        assert not any(d["kind"] == "flying" for d in op.got["event"])
        await op.send(command_payload(1, "start_landing", session=OP, to=None))
        flying = await op.wait_for("event", lambda d: d["kind"] == "flying", timeout_s=5.0)
        assert flying["t_s"] > ready["t_s"]
        await op.wait_for("telemetry", lambda d: d["state"].get("phase") == "flying"
                          and (d["state"].get("omega_rad_s") or 0) > 0.1, timeout_s=5.0)
        await op.send(command_payload(2, "abort", session=OP, to=None))
        res = await asyncio.wait_for(flight, 10.0)
        assert res.outcome == "aborted" and "abort" in res.reason
        assert carrier.sim.mode is FlightMode.HOLD and carrier.sim.armed
        await op.wait_for("event", lambda d: d["kind"] == "abort", timeout_s=5.0)
        assert {a["seq"] for a in op.got["ack"] if a["status"] == "accepted"} >= {1, 2}
