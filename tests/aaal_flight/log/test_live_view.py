"""The live view: a Foxglove WebSocket client subscribes during a flight (the app against the
in-process stub world) and receives the flight log's channels as they are written."""

import asyncio
import json
import struct

import pytest
import websockets

from aaal_flight.follower.app import FlightApp
from aaal_flight.log.reader import iter_messages
from tests.aaal_flight.follower.stub_world import NOT_THE_WATCHDOG, in_process_world

WANT = {"/aaal/tick", "/follower/pose", "/aaal/events"}


async def _watch(port, got: dict[str, list], channels: dict[int, dict],
                 want: set[str] = WANT) -> None:
    """Subscribe to ``want`` on the server at ``port()`` (None: not up yet) and collect."""
    while port() is None:
        await asyncio.sleep(0.02)
    url = f"ws://127.0.0.1:{port()}"
    for _ in range(200):  # a server in another process may not listen yet
        try:
            ws = await websockets.connect(url, subprotocols=["foxglove.sdk.v1"])
            break
        except OSError:
            await asyncio.sleep(0.05)
    async with ws:
        subscribed: dict[int, str] = {}
        async for frame in ws:
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") != "advertise":
                    continue
                subs = []
                for ch in msg["channels"]:
                    channels[ch["id"]] = ch
                    if ch["topic"] in want:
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
    async with in_process_world("log.live.enabled=true", "log.live.port=0",
                                *NOT_THE_WATCHDOG) as (cfg, _):
        app = FlightApp(cfg, log_dir=tmp_path)
        watcher = asyncio.create_task(_watch(lambda: app.live and app.live.port, got,
                                             channels))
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


@pytest.mark.slow
async def test_that_the_ev_bridge_serves_its_status_and_the_poses_it_forwards_live(tmp_path):
    from aaal_flight.harness.dry_run import BridgeProcess, bridge_overrides
    from mocap.base.ports import free_tcp_port, free_udp_port
    from tests.sim_stub.conftest import ARENA_EKF2_PARAMS
    port = free_tcp_port()
    async with in_process_world("external_vision.enabled=true", gps=False,
                                params=ARENA_EKF2_PARAMS) as (cfg, f):
        zport = int(cfg.mocap.zenoh.connect[0].rsplit(":", 1)[1])
        bridge = BridgeProcess("configs/dry_run.toml", [
            *bridge_overrides("follower", f.cfg.gcs_port, free_udp_port(), zport),
            "log.live.enabled=true", f"log.live.port={port}"], 60.0)
        await bridge.start()
        got: dict[str, list] = {}
        channels: dict[int, dict] = {}
        want = {"/ev_bridge/status", "/follower/mocap", "/mocap/follower", "/tf"}
        try:
            watcher = asyncio.create_task(_watch(lambda: port, got, channels, want))
            for _ in range(200):
                if len(got.get("/ev_bridge/status", [])) >= 2 and \
                        len(got.get("/follower/mocap", [])) >= 20:
                    break
                await asyncio.sleep(0.05)
            watcher.cancel()
        finally:
            await bridge.stop()
    status = [s for _, s in got["/ev_bridge/status"]]
    assert len(status) >= 2 and "rate_hz" in status[-1] and "counters" in status[-1]
    # the poses it forwards to PX4, on the app's channels and schemas
    by_topic = {c["topic"]: c for c in channels.values()}
    assert by_topic["/follower/mocap"]["schemaName"] == "foxglove.PoseInFrame"
    assert by_topic["/mocap/follower"]["schemaName"] == "aaal.MocapSample"
    assert by_topic["/tf"]["schemaName"] == "foxglove.FrameTransform"
    poses, raw = got["/follower/mocap"], dict(got["/mocap/follower"])
    assert len(poses) >= 20 and status[-1]["live_errors"] == 0
    for t_ns, d in poses:  # each pose is the sample it came from, at its capture time
        pos = d["pose"]["position"]
        assert [pos["x"], pos["y"], pos["z"]] == raw[t_ns]["p_enu_m"]
        assert round(raw[t_ns]["t_capture_s"] * 1e9) == t_ns
    assert {d["child_frame_id"] for _, d in got["/tf"]} == {"follower_mocap"}
