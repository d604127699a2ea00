"""NatNet → Zenoh bridge, with NatNet frames built here byte by byte (no Motive here)."""

from __future__ import annotations

import json
import math
import socket
import struct
import subprocess
import sys

import numpy as np
import pytest

from mocap.base.frames import quat_from_yaw
from mocap.base.tomlconf import ConfigError, build
from mocap.bridges.natnet import NatNetConfig, NatNetError, frame_to_poses, parse_frame
from mocap.streams.zenoh_io import PoseSubscriber, loopback_config, open_session
from tests.mocap.conftest import free_port, wait_until


def natnet_frame(bodies, frame_number=1, mid_exposure=1_000_000, transmit=1_040_000,
                 with_extras=True) -> bytes:
    """A NatNet 3.x frame of data as Motive lays it out; bodies: (id, xyz, q_xyzw, err, valid)."""
    p = struct.pack("<i", frame_number)
    if with_extras:  # one marker set with two markers, so the parser must step over it
        p += struct.pack("<i", 1) + b"follower\0" + struct.pack("<i", 2)
        p += struct.pack("<6f", *range(6))
        p += struct.pack("<i", 1) + struct.pack("<3f", 9, 9, 9)   # unlabeled marker
    else:
        p += struct.pack("<i", 0) + struct.pack("<i", 0)
    p += struct.pack("<i", len(bodies))
    for rb_id, xyz, q, err, valid in bodies:
        p += struct.pack("<i", rb_id) + struct.pack("<3f", *xyz) + struct.pack("<4f", *q)
        p += struct.pack("<f", err) + struct.pack("<h", 1 if valid else 0)
    if with_extras:
        # one skeleton with one bone, two labeled markers, one force plate, no devices
        p += struct.pack("<i", 1) + struct.pack("<i", 50) + struct.pack("<i", 1)
        p += struct.pack("<i", 51) + struct.pack("<7f", 0, 0, 0, 0, 0, 0, 1)
        p += struct.pack("<f", 0) + struct.pack("<h", 1)
        p += struct.pack("<i", 2) + (struct.pack("<i3ffhf", 1, 0, 0, 0, 0.01, 0, 0.0)) * 2
        p += struct.pack("<i", 1) + struct.pack("<i", 3) + struct.pack("<i", 1)
        p += struct.pack("<i", 2) + struct.pack("<2f", 1.0, 2.0)
        p += struct.pack("<i", 0)
    else:
        p += struct.pack("<iiii", 0, 0, 0, 0)
    p += struct.pack("<II", 0, 0) + struct.pack("<d", 12.25)
    p += struct.pack("<QQQ", mid_exposure, mid_exposure + 10, transmit)
    p += struct.pack("<h", 0) + struct.pack("<i", 0)  # params, end of data
    return struct.pack("<HH", 7, len(p)) + p


# A body in Motive's Y-up frame at x=1, y(up)=2, z=3, yawed +90° about y (up).
_Q_YUP_YAW90_XYZW = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))


def test_that_a_frame_with_every_section_parses_to_its_rigid_bodies() -> None:
    f = parse_frame(natnet_frame([(1, (1, 2, 3), _Q_YUP_YAW90_XYZW, 0.001, True),
                                  (2, (0, 1, 0), (0, 0, 0, 1), 0.0, False)], frame_number=77))
    assert f.frame_number == 77 and f.timestamp_s == 12.25
    assert [rb.id for rb in f.rigid_bodies] == [1, 2]
    assert f.rigid_bodies[0].position_m == (1, 2, 3)
    assert f.rigid_bodies[0].tracking_valid and not f.rigid_bodies[1].tracking_valid
    assert f.stamp_transmit - f.stamp_mid_exposure == 40_000


def test_that_rigid_bodies_become_enu_poses_with_quality_occlusion_and_latency() -> None:
    cfg = NatNetConfig(rigid_bodies=((1, "follower"),), clock_frequency_hz=10e6,
                       marker_error_zero_quality_m=0.004)
    f = parse_frame(natnet_frame([(1, (1, 2, 3), _Q_YUP_YAW90_XYZW, 0.001, True),
                                  (2, (0, 1, 0), (0, 0, 0, 1), 0.0, False)]))
    poses = frame_to_poses(f, cfg, t_receive_s=100.0)
    fol, other = poses
    assert fol.body == "follower" and other.body == "rb2"
    assert fol.p_enu_m == pytest.approx((1.0, -3.0, 2.0))
    assert np.allclose(fol.q_wxyz, quat_from_yaw(math.pi / 2), atol=1e-6)
    assert fol.quality == pytest.approx(0.75) and not fol.occluded and other.occluded
    assert fol.t_capture_s == pytest.approx(100.0 - 0.004)   # 40 000 ticks at 10 MHz
    only = frame_to_poses(f, NatNetConfig(rigid_bodies=((1, "f"),), only_listed=True), 1.0)
    assert [p.body for p in only] == ["f"]
    zup = frame_to_poses(f, NatNetConfig(up_axis="z"), 1.0)
    assert zup[0].p_enu_m == pytest.approx((1, 2, 3))


@pytest.mark.parametrize("cut", [3, 10, 40, 100, -20, -1])
def test_that_truncated_frames_raise_a_natnet_error(cut: int) -> None:
    good = natnet_frame([(1, (1, 2, 3), (0, 0, 0, 1), 0.0, True)])
    bad = good[:cut]
    bad = struct.pack("<HH", 7, len(bad) - 4) + bad[4:] if len(bad) >= 4 else bad
    with pytest.raises(NatNetError):
        parse_frame(bad)


def test_that_other_message_ids_and_wrong_sizes_are_refused() -> None:
    good = natnet_frame([])
    with pytest.raises(NatNetError, match="message id"):
        parse_frame(struct.pack("<HH", 5, len(good) - 4) + good[4:])
    with pytest.raises(NatNetError, match="payload bytes"):
        parse_frame(good + b"\0")


def test_that_the_bridge_config_refuses_unknown_keys() -> None:
    with pytest.raises(ConfigError, match="natnet.toml: data_prot"):
        build(NatNetConfig, {"data_prot": 1}, source="natnet.toml")
    assert build(NatNetConfig, {"rigid_bodies": [[3, "carrier"]]}).rigid_bodies == ((3, "carrier"),)


def test_that_the_bridge_process_publishes_natnet_frames_on_zenoh_in_enu() -> None:
    z_port, udp_port = free_port(), free_port()
    session = open_session(loopback_config(listen_port=z_port))
    sub = PoseSubscriber(session)
    proc = subprocess.Popen(
        [sys.executable, "-m", "mocap.bridges.natnet", "--json", "--idle-timeout-s", "1.0",
         "--set", f"natnet.data_port={udp_port}", "--set", 'natnet.multicast_group=""',
         "--set", 'natnet.bind_address="127.0.0.1"',
         "--set", 'natnet.rigid_bodies=[[1, "follower"]]',
         "--set", "zenoh.multicast_scouting=false",
         "--set", f'zenoh.connect=["tcp/127.0.0.1:{z_port}"]'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        n = [0]

        def send() -> None:
            n[0] += 1
            tx.sendto(natnet_frame([(1, (1, 2, 3), _Q_YUP_YAW90_XYZW, 0.0, True)],
                                   frame_number=n[0]), ("127.0.0.1", udp_port))
            tx.sendto(b"\x07\x00junk", ("127.0.0.1", udp_port))

        assert wait_until(lambda: sub.latest("follower") is not None, timeout_s=10, each=send)
        s = sub.latest("follower")
        assert s.msg.p_enu_m == pytest.approx((1.0, -3.0, 2.0))
        assert np.allclose(s.msg.q_wxyz, quat_from_yaw(math.pi / 2), atol=1e-6)
        assert 0 <= s.msg.t_receive_s - s.msg.t_capture_s < 1.0
        out, err = proc.communicate(timeout=15)
    finally:
        tx.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        sub.close()
        session.close()
    assert proc.returncode == 0, err
    figures = json.loads(out.strip().splitlines()[-1])
    # Datagrams sent before the bridge bound its socket are lost (UDP); the rest all count.
    assert 1 <= figures["frames"] <= n[0] and 1 <= figures["malformed"] <= n[0]
    assert figures["published"] == figures["frames"] and figures["occluded"] == 0
