"""NatNet bridge: the protocol state (pure), the conversion, and the process end to end over
UDP against a NatNet server simulator (no Motive here)."""

from __future__ import annotations

import json
import math
import socket
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap.base.frames import quat_from_yaw
from mocap.base.ports import free_tcp_port, free_udp_port
from mocap.base.tomlconf import ConfigError, build
from mocap.bridges import natnet_wire as w
from mocap.bridges.natnet import NatNetConfig, NatNetSession, frame_to_poses
from mocap.bridges.status import StatusBook, all_status_key
from mocap.bridges.status import decode as decode_status
from mocap.streams.ingest import yup_quat_to_enu_flu
from mocap.streams.schema import KeyConfig
from mocap.streams.zenoh_io import PoseSubscriber, loopback_config, open_session
from tests.mocap.bridges import natnet_build as nb
from tests.mocap.bridges.natnet_sim import NatNetServerSim
from tests.mocap.conftest import wait_until

# A body in Motive's Y-up frame at x=1, y(up)=2, z=3, yawed +90° about y (up).
_Q_YUP_YAW90_XYZW = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))
UNICAST = NatNetConfig(server_address="127.0.0.1", multicast_group="")


def _frame(version=(4, 1), ids=(1, 2), n=1, params=0) -> bytes:
    return nb.frame(version, [(i, (1, 2, 3), _Q_YUP_YAW90_XYZW, 0.001, True) for i in ids],
                    frame_number=n, params=params)


def _connected(cfg=UNICAST, version=(4, 1, 0, 0), names=((1, "follower"), (2, "carrier"))):
    book = StatusBook("natnet", "natnet")
    s = NatNetSession(cfg, book)
    assert s.due(0.0) == [w.connect_packet()]
    s.feed(nb.server_info(version), 0.01)
    if names is not None:
        s.feed(nb.modeldef(version[:2], list(names)), 0.02)
    return s, book


def test_that_rigid_bodies_become_enu_poses_with_quality_occlusion_and_latency() -> None:
    cfg = NatNetConfig(natnet_version="3.0", rigid_bodies=((1, "follower"),),
                       clock_frequency_hz=10e6, marker_error_zero_quality_m=0.004)
    f = w.parse_frame(nb.frame((3, 0), [(1, (1, 2, 3), _Q_YUP_YAW90_XYZW, 0.001, True),
                                        (2, (0, 1, 0), (0, 0, 0, 1), 0.0, False)]), (3, 0))
    fol, other = frame_to_poses(f, cfg, t_receive_s=100.0)
    assert fol.body == "follower" and other.body == "rb2"
    assert fol.p_enu_m == pytest.approx((1.0, -3.0, 2.0))
    assert np.allclose(fol.q_wxyz, quat_from_yaw(math.pi / 2), atol=1e-6)
    q_yup = (_Q_YUP_YAW90_XYZW[3], *_Q_YUP_YAW90_XYZW[:3])
    assert np.allclose(fol.q_wxyz, yup_quat_to_enu_flu(q_yup), atol=1e-7)
    assert fol.quality == pytest.approx(0.75) and not fol.occluded and other.occluded
    assert fol.t_capture_s == pytest.approx(100.0 - 0.004)   # 40 000 ticks at 10 MHz
    only = frame_to_poses(f, NatNetConfig(natnet_version="3.0", rigid_bodies=((1, "f"),),
                                          only_listed=True), 1.0)
    assert [p.body for p in only] == ["f"]
    zup = frame_to_poses(f, NatNetConfig(natnet_version="3.0", up_axis="z"), 1.0)
    assert zup[0].p_enu_m == pytest.approx((1, 2, 3))


def test_that_the_session_connects_keeps_alive_and_asks_for_names() -> None:
    s, book = _connected(names=None)
    assert s.version == (4, 1) and s.server.clock_frequency_hz == 10_000_000
    sent = s.due(0.1)
    assert w.request_packet(w.NAT_KEEPALIVE) in sent
    assert w.request_packet(w.NAT_REQUEST_MODELDEF) in sent
    assert s.due(0.2) == []                       # nothing due again so soon
    assert s.feed(_frame(), 0.3) == []            # no names yet: held, not "rb1"
    assert book.counters()["held_names_stale"] == 2
    s.feed(nb.modeldef((4, 1), [(1, "follower"), (2, "carrier")]), 0.4)
    assert [m.body for m in s.feed(_frame(n=2), 0.5)] == ["follower", "carrier"]
    assert book.snapshot(0.5).state == "streaming"
    assert w.request_packet(w.NAT_KEEPALIVE) in s.due(1.2)


def test_that_multicast_with_commands_sends_no_keepalive() -> None:
    s, _ = _connected(NatNetConfig(server_address="127.0.0.1"))
    assert w.request_packet(w.NAT_KEEPALIVE) not in s.due(5.0)


def test_that_a_model_change_holds_renamed_bodies_until_new_definitions_arrive() -> None:
    s, book = _connected()
    assert [m.body for m in s.feed(_frame(n=1), 1.0)] == ["follower", "carrier"]
    # Motive re-created its assets: id 1 is now the carrier, id 2 is gone.
    assert s.feed(_frame(ids=(1,), n=2, params=w.FRAME_MODELS_CHANGED), 1.1) == []
    assert w.request_packet(w.NAT_REQUEST_MODELDEF) in s.due(1.1)
    assert s.feed(_frame(ids=(1,), n=3), 1.2) == []     # still stale: never "follower"
    s.feed(nb.modeldef((4, 1), [(1, "carrier")]), 1.3)
    assert [m.body for m in s.feed(_frame(ids=(1,), n=4), 1.4)] == ["carrier"]
    assert book.counters()["held_names_stale"] == 2


def test_that_an_unknown_id_is_held_and_the_definitions_asked_again() -> None:
    s, book = _connected()
    s.due(0.5)
    assert [m.body for m in s.feed(_frame(ids=(1, 5), n=1), 1.0)] == ["follower"]
    assert book.counters()["unknown_id"] == 1
    assert w.request_packet(w.NAT_REQUEST_MODELDEF) in s.due(2.0)
    cfg = NatNetConfig(server_address="127.0.0.1", multicast_group="",
                       rigid_bodies=((5, "carrier"),))
    s2, _ = _connected(cfg)
    assert [m.body for m in s2.feed(_frame(ids=(1, 5), n=1), 1.0)] == ["follower", "carrier"]


def test_that_bad_input_is_counted_never_published() -> None:
    s, book = _connected()
    good = _frame(n=10)
    for bad in (b"", b"\x07\x00", good[:-9], _frame(version=(3, 0), n=11),
                struct.pack("<HH", 42, 0), good[:40] + b"\xff" * (len(good) - 40)):
        assert s.feed(bad, 1.0) == []
    c = book.counters()
    assert c["malformed_frame"] >= 4 and c["unknown_message"] == 1
    msgs = s.feed(good, 1.1)
    assert [m.body for m in msgs] == ["follower", "carrier"]
    for m in msgs:  # as the bridge does with what it published
        book.published(m.body, 7, m.t_capture_s, 1.1)
    assert s.feed(_frame(n=9), 1.2) == [] and book.counters()["out_of_order_frame"] == 1
    s.feed(_frame(n=15), 1.3)
    assert book.counters()["dropped_frames"] == 4
    assert {b.body: b.dropped for b in book.snapshot(1.3).bodies} == {"follower": 4,
                                                                       "carrier": 4}
    s.feed(nb.modeldef((4, 1), [(1, "a")])[:-3], 1.4)
    assert book.counters()["malformed_modeldef"] == 1
    nan = nb.frame((4, 1), [(1, (math.nan, 0, 0), (0, 0, 0, 1), 0.0, True)], frame_number=16)
    assert s.feed(nan, 1.5) == [] and book.counters()["bad_pose"] == 1
    nan_q = nb.frame((4, 1), [(1, (0, 0, 0), (math.nan, 0, 0, 1), 0.0, True),
                              (2, (0, 0, 0), (0, 0, 0, 0), 0.0, True)], frame_number=17)
    assert s.feed(nan_q, 1.6) == []
    assert book.counters()["bad_pose"] == 2 and book.counters()["never_seen"] == 1


def test_that_frames_before_the_server_answers_and_unsupported_servers_are_refused() -> None:
    book = StatusBook("natnet", "natnet")
    s = NatNetSession(UNICAST, book)
    assert s.feed(_frame(), 0.0) == [] and book.counters()["frame_before_serverinfo"] == 1
    s.feed(nb.server_info((2, 9, 0, 0)), 0.1)
    assert s.refused and book.snapshot(0.1).state == "refused"
    assert s.due(5.0) == [] and s.feed(_frame(version=(3, 0)), 0.2) == []


def test_that_a_passive_listener_needs_a_version_and_parses_with_it() -> None:
    with pytest.raises(ValueError, match="natnet_version"):
        NatNetConfig(natnet_version="")
    with pytest.raises(ConfigError, match="natnet.toml: .*natnet_version .2.9.: NatNet 2.9 is not"):
        build(NatNetConfig, {"natnet_version": "2.9"}, source="natnet.toml")
    with pytest.raises(ConfigError, match="natnet.toml: data_prot"):
        build(NatNetConfig, {"data_prot": 1, "natnet_version": "4.1"}, source="natnet.toml")
    s = NatNetSession(NatNetConfig(natnet_version="4.0"), StatusBook("n", "natnet"))
    assert s.due(0.0) == []
    assert [m.body for m in s.feed(_frame(version=(4, 0)), 0.0)] == ["rb1", "rb2"]


def _bridge_cmd(z_port: int, server_port: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "mocap.bridges.natnet", "--json",
            "--set", 'natnet.server_address="127.0.0.1"', "--set", 'natnet.multicast_group=""',
            "--set", f"natnet.command_port={server_port}",
            "--set", 'natnet.bind_address="127.0.0.1"',
            "--set", "natnet.keepalive_s=0.2", "--set", "status_period_s=0.2",
            "--set", "zenoh.multicast_scouting=false",
            "--set", f'zenoh.connect=["tcp/127.0.0.1:{z_port}"]', *extra]


def test_that_the_bridge_streams_from_a_natnet_server_over_udp_end_to_end() -> None:
    z_port = free_tcp_port()
    session = open_session(loopback_config(listen_port=z_port))
    sub = PoseSubscriber(session)
    statuses = []
    status_sub = session.declare_subscriber(
        all_status_key(KeyConfig()), lambda s: statuses.append(decode_status(s.payload.to_bytes())))
    with NatNetServerSim(rate_hz=120, client_timeout_s=1.5) as sim:
        proc = subprocess.Popen(_bridge_cmd(z_port, sim.port, "--idle-timeout-s", "1.5"),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert wait_until(lambda: sub.latest("carrier") is not None, timeout_s=15)
            s = sub.latest("follower")
            p, q = sim.pose_of(1, 101)
            assert s.msg.p_enu_m[0] == pytest.approx(1.0) and s.msg.p_enu_m[2] == pytest.approx(1.0)
            assert 0 <= s.msg.t_receive_s - s.msg.t_capture_s < 1.0
            # Hostile datagrams from the server's own address are counted, not published.
            for _ in range(5):
                sim.inject(b"\x07\x00junk")
                sim.inject(_frame(version=(3, 0), n=1))
            # Motive's assets change mid-stream: id 2 is renamed.
            sim.set_bodies({1: "follower", 2: "carrier2"})
            assert wait_until(lambda: sub.latest("carrier2") is not None, timeout_s=10)
            assert wait_until(lambda: any(st.counter("malformed_frame") >= 10 for st in statuses),
                              timeout_s=5)
            # Keep-alives hold the unicast stream beyond the server's client timeout.
            n_before = sim.frames_sent
            assert wait_until(lambda: sim.frames_sent > n_before + 240, timeout_s=15)
            assert sim.connects == 1 and sim.keepalives >= 3 and sim.modeldef_requests >= 2
            assert sim.requested_version[:2] == (4, 1)
        finally:
            sim.client = None  # stop streaming: the bridge ends after its idle timeout
            out, err = proc.communicate(timeout=20)
    status_sub.undeclare()
    sub.close()
    session.close()
    assert proc.returncode == 0, err
    figures = json.loads(out.strip().splitlines()[-1])
    assert figures["counters"]["malformed_frame"] >= 10
    assert figures["published"] >= 2 * 120
    last = statuses[-1]
    assert last.state == "streaming" and {b.body for b in last.bodies} >= {"follower", "carrier2"}
    fol = next(b for b in last.bodies if b.body == "follower")
    assert fol.publisher_id == s.msg.publisher_id and fol.published > 100


def test_that_a_server_of_an_unsupported_version_stops_the_bridge(tmp_path) -> None:
    z_port = free_tcp_port()
    session = open_session(loopback_config(listen_port=z_port))
    cfg = tmp_path / "natnet.toml"
    cfg.write_text('bridge_name = "motive"\n')
    with NatNetServerSim(version=(2, 10, 0, 0)) as sim:  # through the aaal command
        cmd = _bridge_cmd(z_port, sim.port, "--idle-timeout-s", "5")
        cmd[1:3] = ["-m", "aaal_flight", "mocap-bridge", "natnet", str(cfg)]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    session.close()
    assert r.returncode == 1
    assert "not supported" in json.loads(r.stdout.strip().splitlines()[-1])["refused"]


def test_that_a_passive_listener_takes_frames_on_its_port() -> None:
    z_port, udp_port = free_tcp_port(), free_udp_port()
    session = open_session(loopback_config(listen_port=z_port))
    sub = PoseSubscriber(session)
    proc = subprocess.Popen(
        [sys.executable, "-m", "mocap.bridges.natnet", "--json", "--idle-timeout-s", "1.0",
         "--natnet-version", "3.0", "--set", f"natnet.data_port={udp_port}",
         "--set", 'natnet.multicast_group=""', "--set", 'natnet.bind_address="127.0.0.1"',
         "--set", 'natnet.rigid_bodies=[[1, "follower"]]',
         "--set", "zenoh.multicast_scouting=false",
         "--set", f'zenoh.connect=["tcp/127.0.0.1:{z_port}"]'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        n = [0]

        def send() -> None:
            n[0] += 1
            tx.sendto(_frame(version=(3, 0), ids=(1,), n=n[0]), ("127.0.0.1", udp_port))

        assert wait_until(lambda: sub.latest("follower") is not None, timeout_s=10, each=send)
        assert sub.latest("follower").msg.p_enu_m == pytest.approx((1.0, -3.0, 2.0))
        out, err = proc.communicate(timeout=15)
    finally:
        tx.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        sub.close()
        session.close()
    assert proc.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["frames"] >= 1


@settings(deadline=None, max_examples=200)
@given(data=st.data())
def test_that_no_mutated_datagram_crashes_the_session(data) -> None:
    s, book = _connected()
    good = bytearray(_frame(n=5))
    for _ in range(data.draw(st.integers(1, 8))):
        at = data.draw(st.integers(0, len(good) - 1))
        good[at] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(good)))
    for msg in s.feed(bytes(good[:cut]), 1.0):  # counted or published, never raised
        assert msg.body in ("follower", "carrier")


@settings(deadline=None, max_examples=100)
@given(q=st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(c * c for c in q) > 1e-3))
def test_that_the_bridge_turns_any_attitude_as_yup_quat_to_enu_flu(q) -> None:
    cfg = NatNetConfig(natnet_version="4.1")
    f = w.parse_frame(nb.frame((4, 1), [(1, (0, 0, 0), (q[1], q[2], q[3], q[0]), 0.0, True)]),
                      (4, 1))
    (m,) = frame_to_poses(f, cfg, 0.0)
    n = math.sqrt(sum(c * c for c in q))
    ref = yup_quat_to_enu_flu(tuple(np.float32(c) / n for c in q))
    assert np.allclose(m.q_wxyz, ref, atol=1e-6) or np.allclose(m.q_wxyz, -np.array(ref),
                                                                 atol=1e-6)


def test_that_datagrams_from_another_address_are_refused() -> None:
    from mocap.base.ports import free_udp_port
    from mocap.bridges.natnet_io import NatNetBridge

    port = free_udp_port()
    cfg = NatNetConfig(natnet_version="4.1", multicast_group="", bind_address="127.0.0.1",
                       data_port=port, source_address="127.0.0.2")
    book, out = StatusBook("natnet", "natnet"), []
    bridge = NatNetBridge(cfg, lambda m: out.append(m) or m, book)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(_frame(ids=(1,)), ("127.0.0.1", port))   # from 127.0.0.1: not Motive
        assert wait_until(lambda: bridge.step(0.05) or book.counters().get("foreign_source"))
        assert out == []
    finally:
        tx.close()
        bridge.close()


def test_that_two_ids_under_one_name_are_both_held() -> None:
    s, book = _connected(names=((1, "follower"), (2, "follower"), (3, "carrier")))
    assert [m.body for m in s.feed(_frame(ids=(1, 2, 3), n=1), 1.0)] == ["carrier"]
    assert book.counters()["duplicate_name"] == 2
    cfg = NatNetConfig(server_address="127.0.0.1", multicast_group="",
                       rigid_bodies=((5, "carrier"),))
    s2, book2 = _connected(cfg, names=((3, "carrier"), (5, "spare")))
    assert [m.body for m in s2.feed(_frame(ids=(3, 5), n=1), 1.0)] == ["carrier"]
    assert book2.counters()["duplicate_name"] == 1   # id 3's definition takes id 5's name
    with pytest.raises(ConfigError, match="at most once"):
        build(NatNetConfig, {"rigid_bodies": [[1, "a"], [2, "a"]]}, source="natnet.toml")


def test_that_a_silent_server_is_connected_again() -> None:
    s, book = _connected()
    assert [m.body for m in s.feed(_frame(n=500), 1.0)] == ["follower", "carrier"]
    assert w.connect_packet() not in s.due(3.5)
    assert s.due(4.1) == [w.connect_packet()]          # 3 s of silence: Motive restarted?
    assert book.counters()["reconnects"] == 1 and book.snapshot(4.1).state == "connecting"
    s.feed(nb.server_info((4, 1, 0, 0)), 4.2)
    assert s.feed(_frame(n=1), 4.25) == []              # names not known to be current yet
    s.feed(nb.modeldef((4, 1), [(1, "follower"), (2, "carrier")]), 4.3)
    # Motive counts frames from the start again: taken, not refused as out of order.
    assert [m.body for m in s.feed(_frame(n=3), 4.4)] == ["follower", "carrier"]
