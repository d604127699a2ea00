"""Generated malformed commands sent through a real broker: every one refused, link lives on."""

from __future__ import annotations

import asyncio
import json

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from aaal_flight.ground.link import GroundLink
from aaal_flight.ground.schema import command_payload
from tests.conftest import SPEED_CHECKS

from .conftest import Broker
from .test_link_broker import operator, running, until
from .test_validator import _is_valid_command, json_values, mutated_commands

OP = "0a" * 8  # the test operator's console session

malformed = (st.binary(max_size=200)
             | (mutated_commands | json_values).filter(lambda d: not _is_valid_command(d))
             .map(lambda d: json.dumps(d).encode()))


@settings(max_examples=4, deadline=None,
          suppress_health_check=[*SPEED_CHECKS, HealthCheck.function_scoped_fixture])
@given(payloads=st.lists(malformed, min_size=10, max_size=25))
# a malformed command with the good one's seq, refused before it (found by hypothesis)
@example(payloads=[json.dumps({"type": "command", "cmd": "hold", "seq": 1, "to": None,
                               "session": OP}).encode(), *[b"x"] * 9])
def test_that_generated_malformed_payloads_over_mqtt_are_all_refused(
        broker: Broker, payloads: list[bytes]) -> None:
    async def scenario() -> tuple[list[dict], list[int]]:
        link = GroundLink(broker.link_config())
        async with operator(broker) as op, running(link):
            await until(lambda: link.connected)
            for raw in payloads:
                await op.send(raw)
            # a good one after the storm
            await op.send(command_payload(1, "hold", session=OP, to=None))
            # its acceptance, not the first ack that says seq 1: a generated malformed command
            # can carry seq 1 too, and its refusal came first (hypothesis found one)
            await op.wait_for("ack", lambda d: d["seq"] == 1 and d["status"] == "accepted",
                              timeout_s=10)
            return op.got["ack"], [c.seq for c in link.take_commands()]

    acks, taken = asyncio.run(scenario())
    # Random bytes might spell a valid command (never seen in practice); none of ours are.
    bad = acks[:-1]
    assert len(bad) == len(payloads)
    assert all(a["status"] == "refused" for a in bad), [a for a in bad if a["status"] != "refused"]
    assert acks[-1]["status"] == "accepted" and taken == [1]
