"""geometry_msgs/PoseStamped in CDR against byte vectors written out by hand from the spec."""

from __future__ import annotations

import time

import pytest

from mocap.base.ports import free_tcp_port
from mocap.bridges.ros2 import (
    CdrDecodeError,
    PoseStamped,
    Ros2Relay,
    decode_pose_stamped,
    encode_pose_stamped,
)
from mocap.streams.zenoh_io import PosePublisher, PoseSubscriber, loopback_config, open_session
from tests.mocap.conftest import wait_until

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


def test_that_hand_written_vectors_decode() -> None:
    ps = decode_pose_stamped(VECTOR_WORLD)
    assert ps == PoseStamped(1.5, "world", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
    assert decode_pose_stamped(VECTOR_EMPTY) == PoseStamped(0.0, "", (0, 0, 0), (1, 0, 0, 0))
    assert decode_pose_stamped(VECTOR_EMPTY_BE).p_m == (-1.0, 0.0, 0.0)
    # DDS pads samples to 4 bytes; trailing padding must be accepted.
    assert decode_pose_stamped(VECTOR_WORLD + b"\0\0\0\0").frame_id == "world"


def test_that_the_encoder_produces_the_hand_written_vectors() -> None:
    assert encode_pose_stamped(PoseStamped(1.5, "world", (1, 2, 3), (0, 0, 0, 1))) == VECTOR_WORLD
    assert encode_pose_stamped(PoseStamped(0.0, "", (0, 0, 0), (1, 0, 0, 0))) == VECTOR_EMPTY


@pytest.mark.parametrize("data, words", [
    (b"\x00\x07\x00\x00" + VECTOR_WORLD[4:], "encapsulation"),
    (VECTOR_WORLD[:10], "too short"),
    (VECTOR_WORLD[:4] + VECTOR_WORLD[4:12] + b"\xff\x00\x00\x00" + VECTOR_WORLD[16:], "length"),
    (VECTOR_WORLD[:21] + b"X" + VECTOR_WORLD[22:], "NUL"),
    (VECTOR_WORLD[:-1], "56 bytes"),
])
def test_that_malformed_cdr_raises_a_decode_error(data: bytes, words: str) -> None:
    with pytest.raises(CdrDecodeError, match=words):
        decode_pose_stamped(data)


def test_that_a_ros2_pose_stream_on_zenoh_is_relayed_onto_our_key() -> None:
    port = free_tcp_port()
    a = open_session(loopback_config(listen_port=port))
    b = open_session(loopback_config(connect_ports=[port]))
    try:
        sub = PoseSubscriber(a)
        relay = Ros2Relay(a, "vrpn_mocap/follower/pose", PosePublisher(a, "follower"))
        ros_pub = b.declare_publisher("vrpn_mocap/follower/pose")

        def put() -> None:
            ros_pub.put(VECTOR_WORLD)
            ros_pub.put(b"\x00\x01\x00\x00junk")

        assert wait_until(lambda: sub.latest("follower") is not None, each=put)
        s = sub.latest("follower")
        assert s.msg.p_enu_m == (1.0, 2.0, 3.0) and s.msg.q_wxyz == (0.0, 0.0, 0.0, 1.0)
        assert abs(s.msg.t_capture_s - time.monotonic()) < 5.0  # receive-time stamping
        assert wait_until(lambda: relay.malformed >= 1)
        assert relay.relayed >= 1
        relay.close()
    finally:
        b.close()
        a.close()
