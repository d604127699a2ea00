"""The live view: a Foxglove WebSocket client subscribes during a flight (the app against the
in-process stub world) and receives the flight log's channels as they are written."""

import asyncio
import json
import struct

import pytest
import websockets

from aaal_flight.follower.app import FlightApp
from aaal_flight.log.reader import iter_messages
from tests.aaal_flight.follower.stub_world import in_process_world

WANT = {"/aaal/tick", "/follower/pose", "/aaal/events"}


async def _watch(app: FlightApp, got: dict[str, list], channels: dict[int, dict]) -> None:
    while app.live is None:
        await asyncio.sleep(0.02)
    url = f"ws://127.0.0.1:{app.live.port}"
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
        subscribed: dict[int, str] = {}
        async for frame in ws:
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") != "advertise":
                    continue
                subs = []
                for ch in msg["channels"]:
                    channels[ch["id"]] = ch
                    if ch["topic"] in WANT:
                        sid = len(subscribed) + 1
                        subscribed[sid] = ch["topic"]
                        subs.append({"id": sid, "channelId": ch["id"]})
                if subs:
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif frame[0] == 0x01:  # message data: sub id, log time, payload
                sid, t_ns = struct.unpack_from("<IQ", frame, 1)
                got.setdefault(subscribed[sid], []).append((t_ns, json.loads(frame[13:])))


@pytest.mark.slow
async def test_that_a_websocket_client_receives_the_flight_live(tmp_path):
    got: dict[str, list] = {}
    channels: dict[int, dict] = {}
    async with in_process_world("log.live.enabled=true", "log.live.port=0") as (cfg, _):
        app = FlightApp(cfg, log_dir=tmp_path)
        watcher = asyncio.create_task(_watch(app, got, channels))
        result = await app.run()
        await asyncio.sleep(0.2)
        watcher.cancel()
    assert result.landed, result.reason
    assert WANT <= set(got), (set(got), [c["topic"] for c in channels.values()])
    by_topic = {c["topic"]: c for c in channels.values()}
    assert by_topic["/follower/pose"]["schemaName"] == "foxglove.PoseInFrame"
    assert by_topic["/aaal/tick"]["encoding"] == "json"
    # what came live is what the log holds: the same rows, bit for bit, in order
    logged = {m.log_time_ns: m.json() for m in iter_messages(result.log_dir, ["/aaal/tick"])}
    live = got["/aaal/tick"]
    assert len(live) > 50
    assert all(logged[t] == row for t, row in live)
    assert any(e["kind"] == "offboard" for _, e in got["/aaal/events"])


def test_that_the_live_view_is_off_by_default():
    from aaal_flight.follower.config import FlightConfig
    assert FlightConfig().log.live.enabled is False
    assert FlightConfig().log.live.host == "127.0.0.1"
