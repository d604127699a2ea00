"""geometry_msgs/PoseStamped in CDR (through rosbags), checked on byte vectors written out by
hand from the spec and on messages that rosbags itself encodes; the relay and the
``aaal mocap-bridge ros2`` command over Zenoh on loopback."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap.base.ports import free_tcp_port
from mocap.bridges.ros2 import (
    CdrDecodeError,
    PoseStamped,
    Ros2Relay,
    decode_pose_stamped,
    encode_pose_stamped,
)
from mocap.bridges.status import StatusBook, all_status_key
from mocap.bridges.status import decode as decode_status
from mocap.streams.schema import KeyConfig
from mocap.streams.zenoh_io import PosePublisher, PoseSubscriber, loopback_config, open_session
from tests.mocap.conftest import wait_until

typesys = pytest.importorskip("rosbags.typesys")

# stamp 1.5 s, frame_id "world", position (1, 2, 3), orientation x=0 y=0 z=1 w=0.
# Offsets count from the end of the encapsulation header: the string ends at 18, so 6 bytes
# of padding put the first float64 at 24.
VECTOR_WORLD = bytes.fromhex(
    "00010000"                          # CDR little-endian encapsulation
    "01000000"                          # sec = 1
    "0065cd1d"                          # nanosec = 500 000 000
    "06000000" "776f726c6400"           # "world" + NUL, length 6
    "000000000000"                      # pad to 8
    "000000000000f03f" "0000000000000040" "0000000000000840"   # 1.0 2.0 3.0
    "0000000000000000" "0000000000000000"                      # x y
    "000000000000f03f" "0000000000000000"                      # z w
)
# Empty frame_id (length 1, just NUL), sec 0, nanosec 0: 13 bytes, 3 of padding.
VECTOR_EMPTY = bytes.fromhex(
    "00010000" "00000000" "00000000" "01000000" "00" "000000"
    + "0000000000000000" * 3 + "0000000000000000" * 3 + "000000000000f03f")
# Big-endian form of VECTOR_EMPTY with position x = -1.0.
VECTOR_EMPTY_BE = bytes.fromhex(
    "00000000" "00000000" "00000000" "00000001" "00" "000000"
    "bff0000000000000" + "0000000000000000" * 2 + "0000000000000000" * 3 + "3ff0000000000000")


def _rosbags_message(stamp_sec: int, nanosec: int, frame_id: str, p, q_xyzw):
    """A PoseStamped built with rosbags' own types (not ours)."""
    ts = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    t = ts.types
    return ts, t["geometry_msgs/msg/PoseStamped"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=stamp_sec, nanosec=nanosec),
            frame_id=frame_id),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=t["geometry_msgs/msg/Quaternion"](*q_xyzw)))


def test_that_hand_written_vectors_decode() -> None:
    ps = decode_pose_stamped(VECTOR_WORLD)
    assert ps == PoseStamped(1.5, "world", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
    assert decode_pose_stamped(VECTOR_EMPTY) == PoseStamped(0.0, "", (0, 0, 0), (1, 0, 0, 0))
    assert decode_pose_stamped(VECTOR_EMPTY_BE).p_m == (-1.0, 0.0, 0.0)
    # Padding declared in the encapsulation options (low two bits of byte 3) is accepted.
    padded = VECTOR_WORLD[:3] + b"\x02" + VECTOR_WORLD[4:] + b"\0\0"
    assert decode_pose_stamped(padded).frame_id == "world"


def test_that_the_encoder_produces_the_hand_written_vectors() -> None:
    assert encode_pose_stamped(PoseStamped(1.5, "world", (1, 2, 3), (0, 0, 0, 1))) == VECTOR_WORLD
    assert encode_pose_stamped(PoseStamped(0.0, "", (0, 0, 0), (1, 0, 0, 0))) == VECTOR_EMPTY
    assert encode_pose_stamped(PoseStamped(0.0, "", (-1, 0, 0), (1, 0, 0, 0)),
                               little_endian=False) == VECTOR_EMPTY_BE


@settings(deadline=None, max_examples=50)
@given(sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 999_999_999),
       frame_id=st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"),
                        max_size=20),
       p=st.tuples(*[st.floats(allow_nan=False, allow_infinity=False)] * 3),
       q=st.tuples(*[st.floats(-1, 1)] * 4), le=st.booleans())
def test_that_messages_rosbags_encodes_decode_to_their_fields(sec, nanosec, frame_id, p, q,
                                                               le) -> None:
    ts, msg = _rosbags_message(sec, nanosec, frame_id, p, q)
    data = bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped", little_endian=le))
    ps = decode_pose_stamped(data)
    assert ps.stamp_s == sec + nanosec * 1e-9 and ps.frame_id == frame_id
    assert ps.p_m == p and ps.q_wxyz == (q[3], q[0], q[1], q[2])


@pytest.mark.parametrize("data", [
    b"\x00\x07\x00\x00" + VECTOR_WORLD[4:],                      # not plain CDR
    VECTOR_WORLD[:10],                                           # too short
    VECTOR_WORLD[:12] + b"\xff\x00\x00\x00" + VECTOR_WORLD[16:],  # string length too long
    VECTOR_WORLD[:21] + b"X" + VECTOR_WORLD[22:],                # string not NUL-terminated
    VECTOR_WORLD[:-1],                                           # pose cut short
    VECTOR_WORLD + b"\0\0\0\0",                                  # undeclared trailing bytes
    VECTOR_WORLD[:3] + b"\x02" + VECTOR_WORLD[4:] + b"\x01\x01",  # padding that is not zero
    VECTOR_WORLD[:8] + b"\x00\xca\x9a\x3b" + VECTOR_WORLD[12:],  # nanosec = 1e9
])
def test_that_malformed_cdr_raises_a_decode_error(data: bytes) -> None:
    with pytest.raises(CdrDecodeError):
        decode_pose_stamped(data)


def test_that_a_ros2_pose_stream_on_zenoh_is_relayed_onto_our_key() -> None:
    port = free_tcp_port()
    a = open_session(loopback_config(listen_port=port))
    b = open_session(loopback_config(connect_ports=[port]))
    try:
        sub = PoseSubscriber(a)
        book = StatusBook("ros2", "ros2")
        relay = Ros2Relay(a, "/vrpn_mocap/follower/pose", PosePublisher(a, "follower"),
                          book=book)
        ros_pub = b.declare_publisher("vrpn_mocap/follower/pose")
        zero_q = encode_pose_stamped(PoseStamped(0.0, "w", (0, 0, 0), (0, 0, 0, 0)))

        def put() -> None:
            ros_pub.put(VECTOR_WORLD)
            ros_pub.put(b"\x00\x01\x00\x00junk")
            ros_pub.put(zero_q)

        assert wait_until(lambda: sub.latest("follower") is not None, each=put)
        s = sub.latest("follower")
        assert s.msg.p_enu_m == (1.0, 2.0, 3.0) and s.msg.q_wxyz == (0.0, 0.0, 0.0, 1.0)
        assert abs(s.msg.t_capture_s - time.monotonic()) < 5.0  # receive-time stamping
        assert wait_until(lambda: book.counters().get("bad_pose", 0) >= 1)
        assert book.counters()["malformed_cdr"] >= 1 and relay.relayed >= 1
        snap = book.snapshot(time.monotonic())
        assert snap.bodies[0].publisher_id == s.msg.publisher_id
        assert snap.bodies[0].rejected == relay.malformed
        relay.close()
    finally:
        b.close()
        a.close()


def test_that_aaal_mocap_bridge_ros2_relays_the_configured_topics(tmp_path) -> None:
    port = free_tcp_port()
    cfg = tmp_path / "ros2.toml"
    cfg.write_text('bridge_name = "arena_ros"\nstatus_period_s = 0.2\n[ros2]\n'
                   'topics = [["/mocap4r2/carrier/pose", "carrier"]]\n'
                   f'[zenoh]\nmulticast_scouting = false\nconnect = ["tcp/127.0.0.1:{port}"]\n')
    a = open_session(loopback_config(listen_port=port))
    sub = PoseSubscriber(a)
    statuses = []
    ss = a.declare_subscriber(all_status_key(KeyConfig()),
                              lambda s: statuses.append(decode_status(s.payload.to_bytes())))
    ros_pub = a.declare_publisher("mocap4r2/carrier/pose")
    proc = subprocess.Popen([sys.executable, "-m", "aaal_flight", "mocap-bridge", "ros2",
                             str(cfg), "--seconds", "4", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        q = (0.0, 0.0, math.sin(0.3), math.cos(0.3))  # x y z w
        msg = encode_pose_stamped(PoseStamped(7.0, "world", (4.0, 5.0, 6.0),
                                              (q[3], q[0], q[1], q[2])))
        assert wait_until(lambda: sub.latest("carrier") is not None, timeout_s=15,
                          each=lambda: ros_pub.put(msg))
        assert sub.latest("carrier").msg.p_enu_m == (4.0, 5.0, 6.0)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        ss.undeclare()
        sub.close()
        a.close()
    assert proc.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["relayed"] >= 1
    assert statuses and statuses[-1].bridge == "arena_ros" and statuses[-1].kind == "ros2"
    assert statuses[-1].bodies[0].body == "carrier"


def test_that_a_bad_ros2_config_is_refused_with_its_key(tmp_path) -> None:
    cfg = tmp_path / "ros2.toml"
    cfg.write_text('[ros2]\ntopics = [["a/pose", "x"], ["b/pose", "x"]]\n')
    r = subprocess.run([sys.executable, "-m", "aaal_flight", "mocap-bridge", "ros2", str(cfg)],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "ros2.toml" in r.stderr and "two topics" in r.stderr


def test_that_the_command_prints_its_status_line_while_running(tmp_path) -> None:
    port = free_tcp_port()
    cfg = tmp_path / "ros2.toml"
    cfg.write_text('status_period_s = 0.2\n[ros2]\ntopics = [["a/pose", "carrier"]]\n'
                   f'[zenoh]\nmulticast_scouting = false\nlisten = ["tcp/127.0.0.1:{port}"]\n')
    r = subprocess.run([sys.executable, "-m", "aaal_flight", "mocap-bridge", "ros2", str(cfg),
                        "--seconds", "1"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert "ros2 (ros2) streaming: a/pose -> carrier" in r.stderr
    assert r.stdout.startswith("relayed 0 malformed 0")
