"""The vehicle link listens on one interface and takes only its peer's datagrams.

Before: every shipped config and test listened on ``udpin://0.0.0.0``, and MAVSDK took whatever
reached its port: an 80° ATTITUDE_QUATERNION stream sent as system 1 / component 1 from another
process (the autopilot's own ids, so the id filter cannot tell) reached the app's telemetry and,
in the dry run, killed the motors. Real MAVSDK against the stub over UDP loopback; the spoofer
is pymavlink from its own socket.
"""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path

import numpy as np
import pytest

from aaal_flight.edges.mavlink_gate import heartbeat_ids, parse_peer, split_frames
from aaal_flight.edges.vehicle_link import VehicleLink, VehicleLinkConfig
from mocap.base.frames import quat_to_rotmat
from mocap.base.tomlconf import ConfigError, build, read_toml
from sim_stub.world import running_stub
from tests.aaal_flight.edges.test_vehicle_link import _spoof_attitude

CONFIGS = Path(__file__).resolve().parents[3] / "configs"


def test_that_a_wildcard_listener_is_refused_naming_file_key_and_expected():
    with pytest.raises(ConfigError) as err:
        build(VehicleLinkConfig, {"url": "udpin://0.0.0.0:14540"}, source="arena.toml",
              prefix="vehicle")
    text = str(err.value)
    assert text.startswith("arena.toml: vehicle: url 'udpin://0.0.0.0:14540'")
    assert "expected udpin://ADDRESS:PORT" in text and "listen_any_interface" in text
    for url in ("udpin://:14540", "tcpin://0.0.0.0:5760"):
        with pytest.raises(ConfigError):
            build(VehicleLinkConfig, {"url": url}, source="f.toml", prefix="vehicle")
    # explicitly allowed, or one named interface: taken
    build(VehicleLinkConfig, {"url": "udpin://0.0.0.0:14540", "listen_any_interface": True})
    build(VehicleLinkConfig, {"url": "udpin://192.168.8.2:14540"})
    build(VehicleLinkConfig, {"url": "serial:///dev/ttyTHS1:921600"})


def test_that_a_peer_needs_a_udp_listener_and_an_address():
    with pytest.raises(ConfigError, match="peer 'x' needs url"):
        build(VehicleLinkConfig, {"url": "serial:///dev/ttyTHS1:921600", "peer": "x"})
    with pytest.raises(ConfigError, match="expected an IPv4 address"):
        build(VehicleLinkConfig, {"url": "udpin://127.0.0.1:14540", "peer": "px4.local"})
    assert parse_peer("127.0.0.1") == ("127.0.0.1", None)
    assert parse_peer("10.0.0.5:14580") == ("10.0.0.5", 14580)


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.name)
def test_that_no_shipped_config_listens_on_every_interface(path):
    vehicle = read_toml(path).get("vehicle", {})
    if "url" in vehicle:
        build(VehicleLinkConfig, vehicle, source=str(path), prefix="vehicle")
    assert "0.0.0.0" not in path.read_text(encoding="utf-8")


def test_that_frames_are_split_whole_and_heartbeats_recognised():
    from pymavlink.dialects.v20 import common as mavlink
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
    att = mav.attitude_quaternion_encode(1, 1.0, 0, 0, 0, 0, 0, 0).pack(mav)
    frames, rest = split_frames(b"\x00junk" + hb + att + att[:5])
    assert frames == [hb, att] and rest == att[:5]
    assert heartbeat_ids(hb) == (1, 1) and heartbeat_ids(att) is None


def _tilt_deg(q: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(quat_to_rotmat(q)[2, 2], -1, 1))))


SPOOFS = 20  # spoofed messages each test waits to have been dealt with (refused or taken)


async def _spoofed_tilts(peer: str) -> tuple[list[float], int, VehicleLink]:
    """Connect (with ``peer``, or without a gate), spoof 80° as system 1 / component 1 from
    another socket until the app has dealt with ``SPOOFS`` of them (the gate refused them, or
    without one the app saw them), return the tilts the app saw, the messages sent, the link.

    Waited for by count, not for a fixed second: on a loaded machine a second of the spoofing
    thread was 12 messages, not 50 (the suite under load, 24 Dec 2026)."""
    tilts: list[float] = []
    async with running_stub(vehicles=1, gps=True) as world:
        stub = world.vehicles[0]
        port = int(stub.mavsdk_url.rsplit(":", 1)[1])
        cfg = VehicleLinkConfig(url=stub.mavsdk_url, peer=peer)
        async with VehicleLink(cfg, on_attitude=lambda t, q: tilts.append(_tilt_deg(q))
                               ) as link:
            await link.wait_until(lambda: len(tilts) > 5, 10, "attitude telemetry")
            stop = threading.Event()
            task = asyncio.create_task(asyncio.to_thread(
                _spoof_attitude, port, stop, system=1, component=1))

            def dealt() -> bool:  # or the spoofer gave up (200 sent): the asserts say why
                if task.done():
                    return True
                if link.gate is not None:
                    return link.gate.refused >= SPOOFS
                return sum(t > 70.0 for t in tilts) >= SPOOFS

            await link.wait_until(dealt, 20, "spoofed messages")
            stop.set()
            sent = await task
            n_before = len(tilts)
            await link.wait_until(lambda: len(tilts) > n_before + 5, 10, "telemetry after")
    return tilts, sent, link


async def test_that_a_spoof_with_the_autopilots_ids_from_another_socket_is_refused():
    tilts, sent, link = await _spoofed_tilts(peer="127.0.0.1")
    assert sent >= SPOOFS
    assert max(tilts) < 10.0, "a spoofed attitude reached the app through the gate"
    assert link.gate is not None and link.gate.refused >= sent and link.gate.accepted > 0
    assert link.counters()["peer_refused"] == link.gate.refused  # in the flight summary


async def test_that_without_a_peer_mavsdk_takes_the_spoof():
    # What the gate is for: MAVSDK's own UDP connection takes any sender (the spoof is real)
    tilts, sent, _ = await _spoofed_tilts(peer="")
    assert sent >= SPOOFS and sum(t > 70.0 for t in tilts) >= SPOOFS
