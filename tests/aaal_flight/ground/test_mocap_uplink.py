"""``aaal mocap-status --ground``: bridge statuses reach the operator over a real mosquitto."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys

import aiomqtt

from mocap.base.ports import free_tcp_port
from mocap.bridges.status import StatusBook, StatusPublisher
from mocap.streams.schema import KeyConfig
from mocap.streams.zenoh_io import loopback_config, open_session

from .conftest import PASSWORDS, Broker


async def test_that_bridge_status_is_published_on_the_ground_link(broker: Broker,
                                                                  tmp_path) -> None:
    link = broker.link_config("vehicle")
    ground = tmp_path / "ground.toml"
    ground.write_text(f'[ground]\nhost = "{link.host}"\nport = {link.port}\n'
                      f'vehicle_id = "test1"\nusername = "vehicle"\n'
                      f'password_file = "{link.password_file}"\n')
    z_port = free_tcp_port()
    session = open_session(loopback_config(listen_port=z_port))
    pub = StatusPublisher(session, "natnet", KeyConfig())
    book = StatusBook("natnet", "natnet")
    book.published("follower", 7, 1.0, 1.0)
    book.count("malformed_frame", 2)
    got: list[dict] = []
    async with aiomqtt.Client(broker.host, broker.port, username="operator",
                              password=PASSWORDS["operator"]) as op:
        await op.subscribe("aaal/test1/mocap")
        proc = subprocess.Popen(
            [sys.executable, "-m", "aaal_flight", "mocap-status", "--json", "--seconds", "6",
             "--ground", str(ground), "--set", "zenoh.multicast_scouting=false",
             "--set", f'zenoh.connect=["tcp/127.0.0.1:{z_port}"]'],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

        async def pump() -> None:
            async for m in op.messages:
                got.append(json.loads(m.payload))  # type: ignore[arg-type]
                return

        task = asyncio.create_task(pump())
        try:
            for _ in range(150):
                pub.publish(book.snapshot(1.5))
                if task.done():
                    break
                await asyncio.sleep(0.05)
        finally:
            task.cancel()
            out, err = proc.communicate(timeout=20)
            session.close()
    assert got, err
    doc = got[0]
    assert doc["type"] == "mocap" and doc["vehicle"] == "test1"
    assert doc["status"]["bridge"] == "natnet"
    assert doc["status"]["counters"] == {"malformed_frame": 2}
    assert doc["status"]["bodies"][0]["publisher_id"] == 7
    assert proc.returncode == 0 and '"bridge": "natnet"' in out


def test_that_the_console_shows_a_bridge_status_line() -> None:
    from aaal_flight.ground.console import ConsoleCore
    from aaal_flight.ground.mocap_uplink import mocap_payload
    from aaal_flight.ground.schema import encode
    from mocap.bridges.status import to_dict

    book = StatusBook("natnet", "natnet")
    for k in range(100):
        book.published("follower", 7, k / 100, k / 100)
    book.count("malformed_frame", 3)
    book.set_state("streaming")
    core = ConsoleCore(first_seq=1)
    (line,) = core.handle_message("mocap", encode(mocap_payload("f", to_dict(book.snapshot(1.0)))))
    assert line == "~ mocap natnet streaming: follower 100 Hz  [malformed_frame 3]"
    assert core.handle_message("mocap", b'{"v": 1, "status": 5}')[0].startswith("! bad mocap")
