"""The flight log keeps the ground-link traffic: each accepted operator command and each
telemetry sample sent (the app against the in-process stub and a real mosquitto)."""

from __future__ import annotations

import asyncio

import pytest

from aaal_flight.follower.app import FlightApp
from aaal_flight.ground.schema import CommandKind, command_payload
from aaal_flight.log.reader import iter_messages
from tests.aaal_flight.follower.stub_world import NOT_THE_WATCHDOG, in_process_world

from .conftest import Broker
from .test_link_broker import OP, operator


@pytest.mark.slow
async def test_that_the_ground_link_traffic_is_in_the_flight_log(broker: Broker, tmp_path):
    link = broker.link_config()
    async with in_process_world("ground.enabled=true", f"ground.port={broker.port}",
                                f'ground.vehicle_id="{link.vehicle_id}"',
                                f'ground.password_file="{link.password_file}"',
                                *NOT_THE_WATCHDOG) as (cfg, _):
        app = FlightApp(cfg, log_dir=tmp_path)
        async with operator(broker) as op:
            flight = asyncio.create_task(app.run())
            await op.wait_for("status", lambda d: d["online"] is True, timeout_s=30.0)
            await op.send(command_payload(7, CommandKind.START_LANDING, session=OP, to=None))
            ack = await op.wait_for("ack", lambda d: d["seq"] == 7, timeout_s=30.0)
            result = await flight
    assert ack["status"] == "accepted", ack
    assert result.landed, result.reason
    cmds = [m.json() for m in iter_messages(result.log_dir, ["/ground/commands"])]
    assert [(c["seq"], c["kind"]) for c in cmds] == [(7, "start_landing")]
    tel = [m.json() for m in iter_messages(result.log_dir, ["/ground/telemetry"])]
    assert len(tel) >= 5 and {"q", "e_p_m", "supervisor_action"} <= set(tel[-1])
