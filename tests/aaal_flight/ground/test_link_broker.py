"""GroundLink against a real mosquitto: telemetry, commands, acks, authentication, isolation."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator, Callable
from typing import Any

import aiomqtt
import pytest

from aaal_flight.ground.link import GroundLink
from aaal_flight.ground.schema import CommandKind, command_payload, encode

from .conftest import PASSWORDS, Broker

OP = "0a" * 8  # the test operator's console session

Doc = dict[str, Any]


class Operator:
    """A test operator: collects what the vehicle publishes, by topic leaf."""

    def __init__(self, client: aiomqtt.Client, prefix: str) -> None:
        self.client = client
        self.prefix = prefix
        self.got: dict[str, list[Doc]] = {"telemetry": [], "event": [], "ack": [], "status": []}
        self._changed = asyncio.Event()

    async def pump(self) -> None:
        async for m in self.client.messages:
            leaf = str(m.topic).rsplit("/", 1)[-1]
            self.got.setdefault(leaf, []).append(json.loads(m.payload))  # type: ignore[arg-type]
            self._changed.set()

    async def wait_for(self, leaf: str, pred: Callable[[Doc], bool], timeout_s: float = 5.0
                       ) -> Doc:
        async def scan() -> Doc:
            while True:
                for doc in self.got.get(leaf, []):
                    if pred(doc):
                        return doc
                self._changed.clear()
                await self._changed.wait()
        return await asyncio.wait_for(scan(), timeout_s)

    @property
    def vehicle_session(self) -> str | None:
        """The vehicle session of the latest status or ack seen (commands are sent to it)."""
        docs = [d for leaf in ("status", "ack") for d in self.got.get(leaf, [])
                if d.get("session")]
        return docs[-1]["session"] if docs else None

    async def send(self, payload: Doc | bytes) -> None:
        if isinstance(payload, dict) and payload.get("to", "unset") is None:
            if self.vehicle_session is None:  # the retained status comes on subscribing
                await self.wait_for("status", lambda d: bool(d.get("session")))
            payload = {**payload, "to": self.vehicle_session}
        raw = payload if isinstance(payload, bytes) else encode(payload)
        await self.client.publish(f"{self.prefix}/cmd", raw, qos=1)


@contextlib.asynccontextmanager
async def operator(broker: Broker, user: str = "operator") -> AsyncIterator[Operator]:
    async with aiomqtt.Client(broker.host, broker.port, username=user,
                              password=PASSWORDS[user]) as client:
        op = Operator(client, "aaal/test1")
        for leaf in op.got:
            await client.subscribe(f"aaal/test1/{leaf}", qos=1)
        task = asyncio.create_task(op.pump())
        try:
            yield op
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await task


@contextlib.asynccontextmanager
async def running(link: GroundLink) -> AsyncIterator[asyncio.Task[None]]:
    task = asyncio.create_task(link.run())
    try:
        yield task
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def until(cond: Callable[[], bool], timeout_s: float = 5.0) -> None:
    async def poll() -> None:
        while not cond():
            await asyncio.sleep(0.01)
    await asyncio.wait_for(poll(), timeout_s)


async def test_that_telemetry_and_events_arrive_at_the_operator(broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    async with operator(broker) as op, running(link):
        await until(lambda: link.connected)
        await op.wait_for("status", lambda d: d["online"] is True)
        link.publish_event("mode_change", "OFFBOARD", {"from": "POSCTL"}, t_s=1.0)
        for i in range(30):
            link.publish_telemetry({"q": 1, "e_p_m": [0.1 * i, 0.0, 1.0], "armed": True},
                                   t_s=1.0 + 0.01 * i)
            await asyncio.sleep(0.01)
        # the last sample the rate limit lets through (i = 20, app time 1.2 s): waiting for
        # an earlier one left the count to how fast the broker was
        tel = await op.wait_for("telemetry", lambda d: d["state"]["e_p_m"][0] >= 1.9)
        ev = await op.wait_for("event", lambda d: d["kind"] == "mode_change")
    assert tel["v"] == 1 and tel["vehicle"] == "test1" and tel["state"]["q"] == 1
    assert ev["data"] == {"from": "POSCTL"} and ev["text"] == "OFFBOARD"
    # 30 calls over 0.3 s of app time at 10 Hz: three or four samples, not thirty.
    assert 3 <= len(op.got["telemetry"]) <= 4
    assert [d["n"] for d in op.got["telemetry"]] == sorted(d["n"] for d in op.got["telemetry"])


async def test_that_every_command_round_trips_with_an_ack(broker: Broker) -> None:
    link = GroundLink(broker.link_config(), token_source=lambda: "abcd1234")
    async with operator(broker) as op, running(link):
        await until(lambda: link.connected)
        await op.wait_for("status", lambda d: d["online"] is True)
        seq = 100
        for kind in CommandKind:
            seq += 1
            await op.send(command_payload(seq, kind, session=OP, to=None))
            ack = await op.wait_for("ack", lambda d, s=seq: d["seq"] == s)
            if kind is CommandKind.KILL:
                assert ack["status"] == "confirm" and ack["token"] == "abcd1234"
                seq += 1
                await op.send(command_payload(seq, kind, ack["token"], session=OP, to=None))
                ack = await op.wait_for("ack", lambda d, s=seq: d["seq"] == s)
            assert (ack["status"], ack["cmd"]) == ("accepted", kind.value), ack
        received = link.take_commands()
    assert [c.kind for c in received] == list(CommandKind)
    assert [c.seq for c in received] == [101, 102, 103, 104, 105, 107]


async def test_that_malformed_and_replayed_commands_are_refused_and_the_link_lives_on(
        broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    async with operator(broker) as op, running(link):
        await until(lambda: link.connected)
        await op.send(b"\x00garbage{")
        await op.send(command_payload(5, "hold", session=OP, to=None))
        await op.send(command_payload(5, "hold", session=OP, to=None))  # replay
        await op.send(command_payload(4, "land", session=OP, to=None))  # out of order
        await op.send(command_payload(6, "land", session=OP, to=None))
        last = await op.wait_for("ack", lambda d: d["seq"] == 6)
        await op.wait_for("event", lambda d: d["data"].get("reason") == "out_of_order")
    reasons = [(a["seq"], a["status"], a["reason"]) for a in op.got["ack"]]
    assert reasons == [(None, "refused", "not_json"), (5, "accepted", "ok"),
                       (5, "refused", "replayed"), (4, "refused", "out_of_order"),
                       (6, "accepted", "ok")]
    assert last["status"] == "accepted"
    assert [c.seq for c in link.take_commands()] == [5, 6]
    assert link.stats.commands_refused == 3


async def test_that_an_unauthenticated_client_cannot_connect(broker: Broker) -> None:
    for user, password in ((None, None), ("operator", "wrong")):
        with pytest.raises(aiomqtt.MqttError):
            async with aiomqtt.Client(broker.host, broker.port, username=user,
                                      password=password):
                pass


async def test_that_only_the_operator_account_can_command(broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    async with operator(broker) as op, running(link):
        await until(lambda: link.connected)
        for user, seq in (("vehicle", 50), ("intruder", 60)):
            async with aiomqtt.Client(broker.host, broker.port, username=user,
                                      password=PASSWORDS[user]) as other:
                # The broker accepts the PUBLISH (MQTT 3.1.1 has no way to say no) and drops it.
                await other.publish("aaal/test1/cmd",
                                    encode(command_payload(seq, "kill", session=OP, to=None)),
                                    qos=1)
        # the operator's goes through
        await op.send(command_payload(70, "hold", session=OP, to=None))
        await op.wait_for("ack", lambda d: d["seq"] == 70)
    assert [a["seq"] for a in op.got["ack"]] == [70]
    assert [c.seq for c in link.take_commands()] == [70]


async def test_that_the_intruder_cannot_read_telemetry(broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    async with operator(broker, "intruder") as spy, operator(broker) as op, running(link):
        await until(lambda: link.connected)
        link.publish_event("landing", "touchdown", t_s=2.0)
        await op.wait_for("event", lambda d: d["kind"] == "landing")
        await asyncio.sleep(0.2)
    assert spy.got["event"] == [] and spy.got["status"] == []


async def test_that_a_wrong_vehicle_password_keeps_retrying_without_raising(
        broker: Broker) -> None:
    link = GroundLink(broker.link_config("intruder", password_file=""))
    async with running(link) as task:
        await until(lambda: link.stats.connect_failures >= 3)
        assert not task.done() and not link.connected
        link.publish_telemetry({"q": 0}, t_s=0.0)  # still never blocks nor raises


async def test_that_a_killed_broker_does_not_stop_a_100hz_loop_and_the_link_comes_back(
        broker: Broker) -> None:
    """A toy landing descends 1 cm per 10 ms step while the broker is SIGKILLed and restarted:
    every step runs, publish_* never raises, queues stay bounded, and telemetry resumes."""
    cfg = broker.link_config(telemetry_queue_len=4, event_queue_len=8)
    link = GroundLink(cfg)
    z, steps, log = 1.5, 0, []
    async with operator(broker) as op, running(link):
        await until(lambda: link.connected)
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        while z > 0.0:
            t = loop.time() - t0
            z = max(0.0, z - 0.01)
            steps += 1
            link.publish_telemetry({"q": 1, "z_m": z}, t_s=t)
            if steps % 10 == 0:
                link.publish_event("tick", f"step {steps}", t_s=t)
            log.append((len(link._telemetry), len(link._outbox)))
            if steps == 30:
                broker.stop(kill=True)
            if steps == 90:
                assert not link.connected
                broker.start()
            await asyncio.sleep(0.01)
        assert z == 0.0 and steps == 150
        await until(lambda: link.connected)
        link.publish_event("landing", "touchdown", t_s=loop.time() - t0)
    # The operator's session died with the broker; a fresh one sees the vehicle again.
    async with operator(broker) as op2, running(link):
        await until(lambda: link.connected)
        link.publish_telemetry({"q": 2, "z_m": 0.0}, t_s=10.0)
        tel = await op2.wait_for("telemetry", lambda d: d["state"]["q"] == 2)
    assert max(n for n, _ in log) <= 4 and max(m for _, m in log) <= 8
    assert link.stats.connects >= 2 and link.stats.telemetry_dropped > 0
    assert tel["link"]["connects"] >= 2
    # What was sent before the kill reached the operator.
    assert any(d["state"]["z_m"] > 1.2 for d in op.got["telemetry"])


async def test_that_a_login_using_the_old_fixed_client_id_no_longer_kicks_the_vehicle(
        broker: Broker) -> None:
    # Before, the vehicle's client id was fixed (aaal-vehicle-<id>): any valid login using it
    # kicked the vehicle off the broker, 5 times in 1.5 s.
    link = GroundLink(broker.link_config())
    assert link.client_id != GroundLink(broker.link_config()).client_id  # unique per process
    assert link.session not in link.client_id  # the published session does not reveal it
    async with running(link):
        await until(lambda: link.connected)
        for _ in range(5):
            async with aiomqtt.Client(broker.host, broker.port, username="operator",
                                      password=PASSWORDS["operator"],
                                      identifier="aaal-vehicle-test1"):
                await asyncio.sleep(0.1)
        await asyncio.sleep(0.3)
        assert link.connected and link.stats.connects == 1

