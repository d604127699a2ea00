"""The ground link ends when cancelled, even when its sender swallows the cancellation.

Seen in a full suite run under load: ``test_wire_fuzz`` hung for good at the end of its
scenario — the link's sender lost its cancel inside an acknowledged publish (asyncio.wait_for
on Python 3.11, CPython gh-86296) and went back to waiting for the next message, so the
link's ``_serve`` waited on it forever, and so would the app's shutdown."""

import asyncio

from aaal_flight.ground.link import GroundLink

from .conftest import Broker
from .test_link_broker import until


def test_that_the_link_ends_when_its_sender_swallows_the_cancel(broker: Broker, monkeypatch):
    real_send = GroundLink._send

    async def stubborn_send(self, client):
        try:
            await real_send(self, client)
        except asyncio.CancelledError:
            pass  # lost, as 3.11's wait_for can lose it
        await asyncio.Event().wait()  # back to waiting for a message that never comes

    monkeypatch.setattr(GroundLink, "_send", stubborn_send)

    async def scenario() -> bool:
        link = GroundLink(broker.link_config())
        task = asyncio.create_task(link.run())
        await until(lambda: link.connected)
        task.cancel()
        done, _ = await asyncio.wait({task}, timeout=5.0)
        return bool(done) and task.cancelled()  # (asyncio.run's own cancel ends the old one)

    assert asyncio.run(scenario())
